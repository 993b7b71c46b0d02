"""Mutations of real slicer files (the shipped samples and the corpus): windows of real lines with
lines deleted, repeated, swapped, numbers pushed to extremes, bytes flipped, the end cut off."""

from __future__ import annotations

import pathlib
import random

from hypothesis import example, given, strategies as st

from .conftest import FUZZ
from .harness import ROOT, SHIPPED
from .test_fuzz_process import _process_and_check

SOURCES = sorted((ROOT / "samples").glob("*.gcode")) + sorted((ROOT / "tests" / "corpus").glob("*.gcode"))
_CACHE: dict[pathlib.Path, list[str]] = {}


def _lines(path: pathlib.Path) -> list[str]:
    if path not in _CACHE:
        _CACHE[path] = path.read_bytes().decode("utf-8", "surrogateescape").splitlines(keepends=True)
    return _CACHE[path]


_EXTREMES = ["0", "-0", "1e308", "-1e308", "1e-320", "99999999999", "0.5e1", "²", "", "NaN", "-"]


def mutate(lines: list[str], rng: random.Random, n: int) -> list[str]:
    out = list(lines)
    for _ in range(n):
        if not out:
            break
        k = rng.randrange(len(out))
        op = rng.randrange(8)
        if op == 0:
            del out[k]
        elif op == 1:
            out.insert(k, out[rng.randrange(len(out))])
        elif op == 2:
            j = rng.randrange(len(out))
            out[k], out[j] = out[j], out[k]
        elif op == 3:  # a number pushed to an extreme
            words = out[k].split(" ")
            w = rng.randrange(len(words))
            if words[w][:1].isalpha() and len(words[w]) > 1:
                words[w] = words[w][0] + rng.choice(_EXTREMES)
                out[k] = " ".join(words)
        elif op == 4:  # a byte flipped
            b = bytearray(out[k].encode("utf-8", "surrogateescape"))
            if b:
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
                out[k] = b.decode("utf-8", "surrogateescape")
        elif op == 5:
            out.insert(k, rng.choice(["M3 S255\n", "M5\n", "G91\n", "M82\n", "G92 E0\n", "M600\n",
                                      "T1\n", "G2 I0 J0 E1\n", "G28\n", "\ufeff\n"]))
        elif op == 6:
            out = out[:k]
        else:  # the line ending changed
            out[k] = out[k].rstrip("\r\n") + rng.choice(["\n", "\r\n", "\r", ""])
    return out


@FUZZ
@given(st.sampled_from(SOURCES), st.integers(0, 2 ** 32 - 1), st.sampled_from(SHIPPED))
# Found by this test (issue 11): a ZeroDivisionError in check's planner (a zero I/J arc).
@example(ROOT / "samples" / "cura_bar.gcode", 8808, "sandraw-s180")
# Found at 4,000 examples: a byte-order mark on an empty first line, which the output writes before
# the header; the harness's restore dropped it with the header (the README now says it stays).
@example(ROOT / "samples" / "cura_bar.gcode", 2808, "sandraw-s180")
def test_mutated_real_files(path, seed, profile):
    rng = random.Random(seed)
    lines = _lines(path)
    width = rng.randrange(50, 600)
    start = rng.randrange(max(1, len(lines) - width))
    head = lines[:min(40, start)]  # the start G-code's modes, most of the time
    window = (head if rng.random() < 0.8 else []) + lines[start:start + width]
    text = "".join(mutate(window, rng, rng.randrange(0, 8)))
    _process_and_check(text, profile)
