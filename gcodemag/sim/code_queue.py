"""RepRapFirmware's queue of codes that run with the motion, and when it is full.

RRF queues M3/M4/M5, M42, M106/M107, M104/M140/M141/M144, M117, M280, M300, M420, non-blocking
M291 and G10 P while moves are pending (``src/GCodes/GCodeQueue.cpp``, ``ShouldQueueCode``); each
runs when the moves before it have completed (``executeAtMove``). The queue has
``maxQueuedCodes = 16`` places (``src/Configuration.h``); a code that finds them full is not
read on (``GCodes::ActOnCode``: "we should queue this code but we can't, so wait") until the
oldest queued one has run, and meanwhile no further moves reach the planner.

The report: a code is read while the ``depth_moves`` moves before it are still queued (the motion
queue is full, as in the ``immediate`` model); it finds the code queue full when the 16th code
before it comes after fewer than ``depth_moves`` moves, i.e. has not run yet. The wait ends when
that code's move completes, with ``k - k_oldest`` moves still queued: few of them shorten the
look-ahead (the head slows), none would stop it. What that costs in time is not modelled.
"""

from __future__ import annotations

from collections import deque

__all__ = ["CodeQueue", "QUEUE_PLACES", "queued_by_rrf"]

QUEUE_PLACES = 16
_QUEUED_M = frozenset({"M3", "M4", "M5", "M42", "M106", "M107", "M104", "M140", "M141", "M144", "M117",
                       "M280", "M300", "M420"})
_LISTED = 20


def queued_by_rrf(code: str, words: dict[str, str]) -> bool:
    if code in _QUEUED_M:
        return True
    if code == "G10":
        return "P" in words
    if code == "M291":
        try:
            return float(words.get("S", "1") or 1) < 2
        except ValueError:
            return True
    return False


class CodeQueue:
    def __init__(self, depth_moves: int):
        self.depth_moves = depth_moves
        self.pending_k: deque[int] = deque(maxlen=QUEUE_PLACES)   # moves before the last queued codes
        self.n_codes = 0
        self.n_waits = 0
        self.fewest_moves_left: int | None = None
        self.wait_lines: list[int] = []

    def note(self, k: int, line: int, idle: bool) -> None:
        """A queueable code before move ``k``; ``idle``: no move since the last drain, so RRF runs
        it at once (every earlier queued code has run too)."""
        if idle:
            self.pending_k.clear()
            return
        self.n_codes += 1
        q = self.pending_k
        if len(q) == QUEUE_PLACES and k - q[0] < self.depth_moves:
            left = k - q[0]
            self.n_waits += 1
            self.fewest_moves_left = left if self.fewest_moves_left is None else min(self.fewest_moves_left, left)
            if len(self.wait_lines) < _LISTED:
                self.wait_lines.append(line)
        q.append(k)

    def summary(self) -> dict:
        return {"places": QUEUE_PLACES, "depth_moves": self.depth_moves, "codes": self.n_codes,
                "waits": self.n_waits, "fewest_moves_left": self.fewest_moves_left,
                "wait_lines": list(self.wait_lines)}
