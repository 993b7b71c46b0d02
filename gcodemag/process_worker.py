"""The fork worker of ``jobs=2``: the pipeline's analysis stage in a second process.

The analysis (reading the moves, splitting them where domains meet) needs no output state, so a
forked worker can run ahead of the emitting process: it reads the input again through ``reopen`` and
sends one :class:`gcodemag.process_analysis.ChunkAnalysis` per chunk down a pipe. Both stages cut the
lines with :func:`chunks`, so they agree on every chunk.
"""

from __future__ import annotations

import os
import pickle
import sys
import threading
import traceback
from itertools import islice
from typing import TYPE_CHECKING, Callable, Iterable, Iterator

from .errors import GcodemagError

if TYPE_CHECKING:
    from .process import Processor
    from .process_analysis import ChunkAnalysis
    from .process_records import ProcessSummary

__all__ = ["chunks", "use_two_processes", "AnalysisWorker"]

#: Summary fields the analysis stage fills (the worker sends them back at the end).
_ANALYSIS_FIELDS = ("tool_changes_removed",)


def chunks(lines: Iterable[str], size: int) -> Iterator[tuple[list[str], bool]]:
    """(chunk, is first) over the lines; an empty input still gives one (empty) first chunk. Both
    pipeline stages cut the lines here, so they agree on every chunk."""
    it = iter(lines)
    first = True
    while True:
        chunk = list(islice(it, size))
        full = len(chunk) == size  # before the consumer edits the chunk (the header check pops)
        if not chunk and not first:
            return
        yield chunk, first
        first = False
        if not full:
            return


def use_two_processes(jobs: int | None) -> bool:
    if jobs is not None:
        return jobs >= 2 and _can_fork()
    if not sys.platform.startswith("linux"):
        return False  # fork is not the safe default on macOS, nor there on Windows
    return (len(os.sched_getaffinity(0)) >= 2 and _can_fork()
            and threading.active_count() == 1)  # forking a threaded process can deadlock the child


def _can_fork() -> bool:
    import multiprocessing
    # A daemonic process (e.g. a multiprocessing.Pool worker) may not have children.
    return ("fork" in multiprocessing.get_all_start_methods()
            and not multiprocessing.current_process().daemon)


class AnalysisWorker:
    """The analysis stage in a forked process: it reads the input again through ``reopen`` and
    sends a :class:`ChunkAnalysis` per chunk down a pipe. The pipe's buffer is the queue, so the
    worker runs at most a chunk or two ahead and memory stays bounded. Errors it meets (a bad line)
    come back as the same exception, raised here at the same chunk."""

    def __init__(self, proc: "Processor", reopen: Callable[[], Iterable[str]]) -> None:
        import multiprocessing
        ctx = multiprocessing.get_context("fork")
        for stream in (sys.stdout, sys.stderr):  # the child flushes them: no buffered text twice
            stream.flush()
        self._recv, send = ctx.Pipe(duplex=False)
        # Forked now, before any line is read: the child starts from this processor's fresh state.
        self._child = ctx.Process(target=_analysis_main, args=(proc, reopen, send, self._recv),
                                  name="gcodemag-analysis", daemon=True)
        self._child.start()
        send.close()

    def _get(self):
        try:
            return self._recv.recv()
        except (EOFError, OSError):  # OSError: the pipe ended in the middle of a message
            self._child.join(timeout=1.0)
            code = self._child.exitcode
            raise GcodemagError("the analysis worker process ended unexpectedly"
                                + (f" (exit code {code})" if code is not None else "")
                                + "; run again with jobs=1 (--jobs 1) to process in one process"
                                ) from None

    def next(self) -> ChunkAnalysis:
        kind, value = self._get()
        if kind == "chunk":
            return value
        self.close()
        if kind == "error":
            raise value
        exc, frames = value
        # A bug in the worker is reported once, as in one process: the worker's exception itself,
        # carrying the worker's frames as a note (not a second traceback of its own).
        exc.add_note("raised in the analysis worker process (--jobs 2), at:\n" + frames.rstrip())
        raise exc.with_traceback(None) from None

    def finish(self, summary: "ProcessSummary") -> None:
        kind, value = self._get()
        if kind != "done":
            self.close()
            raise RuntimeError(f"gcodemag analysis worker: unexpected {kind!r} at the end")
        for name in _ANALYSIS_FIELDS:
            setattr(summary, name, value[name])
        self._child.join()
        self._recv.close()

    def close(self) -> None:
        """Stop the worker (an error here, or the output abandoned): never leave it running."""
        if self._child.is_alive():
            self._child.kill()
        self._child.join()
        self._recv.close()


def _analysis_main(proc: "Processor", reopen: Callable[[], Iterable[str]], conn, parent_end) -> None:
    # The fork copied the parent's read end of the pipe: close it, so that when the parent is gone
    # (killed, or it stopped reading) a send fails with a broken pipe instead of blocking forever.
    parent_end.close()
    try:
        for chunk, first in proc._decide_features(chunks(reopen(), proc.opt.chunk_lines)):
            text_hash = hash("".join(chunk))  # forked: the same string hash as in the parent
            analysis = proc._analyse(proc._prepare(chunk, first, []))
            analysis.text_hash = text_hash
            conn.send(("chunk", analysis))
        conn.send(("done", {name: getattr(proc.summary, name) for name in _ANALYSIS_FIELDS}))
    except GcodemagError as exc:
        conn.send(("error", exc))
    except BrokenPipeError:
        pass  # the main process stopped reading (it failed or gave up): nothing to report
    except KeyboardInterrupt:
        pass  # Ctrl-C reaches the whole process group: the main process reports it
    except BaseException:
        exc = sys.exc_info()[1]
        frames = "".join(traceback.format_tb(exc.__traceback__))
        try:
            try:
                conn.send(("crash", (exc.with_traceback(None), frames)))
            except (pickle.PicklingError, TypeError, AttributeError):  # an exception pickle refuses
                conn.send(("crash", (RuntimeError(f"{type(exc).__name__}: {exc}"), frames)))
        except OSError:  # the main process is gone already (a broken pipe): nobody to tell
            pass
    finally:
        conn.close()
