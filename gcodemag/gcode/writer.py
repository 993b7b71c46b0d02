"""Writing the pieces of a split move back as G-code, in the input's own style and precision."""

from __future__ import annotations

__all__ = ["fmt_number", "split_e_relative", "split_relative", "line_ending"]


def fmt_number(value: float, decimals: int) -> str:
    """Fixed-point with ``decimals`` digits, trailing zeros dropped (``10.500`` -> ``10.5``).

    Negative zero prints as ``0``.
    """
    text = f"{value:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    if text in ("-0", ""):
        text = "0"
    return text


def split_e_relative(text: str, fractions: list[float], min_decimals: int = 0) -> list[str]:
    """Share a relative E value among pieces so their printed values add up exactly to ``text``.

    ``fractions`` are the pieces' shares of the move (summing to 1). The value is handled in integer
    units of its last printed digit, so no unit is lost or created.
    """
    total = float(text)
    cumulative, acc = [], 0.0
    for f in fractions:
        acc += f
        cumulative.append(min(acc, 1.0) * total)
    return split_relative(text, cumulative, min_decimals)


def split_relative(text: str, cumulative: list[float], min_decimals: int) -> list[str]:
    """Relative coordinate pieces: ``cumulative`` are the piece end offsets from the move's start
    (the last one is replaced by ``text`` itself); the printed pieces add up exactly to ``text``."""
    negative = text.startswith("-")
    body = text.lstrip("+-")
    dec = len(body) - body.find(".") - 1 if "." in body else 0
    units = int(body.replace(".", "") or "0")
    if dec < min_decimals:
        units *= 10 ** (min_decimals - dec)
        dec = min_decimals
    total = -units if negative else units
    scale = 10 ** dec
    marks = [round(v * scale) for v in cumulative[:-1]] + [total]
    out = []
    prev = 0
    for m in marks:
        piece = m - prev
        prev = m
        out.append(_units_text(abs(piece), dec, piece < 0))
    return out


def _units_text(units: int, dec: int, negative: bool) -> str:
    s = str(units)
    if dec:
        s = s.rjust(dec + 1, "0")
        s = s[:-dec] + "." + s[-dec:]
        s = s.rstrip("0").rstrip(".")
    if negative and units:
        s = "-" + s
    return s


def line_ending(raw: str) -> str:
    if raw.endswith("\r\n"):
        return "\r\n"
    if raw.endswith("\n"):
        return "\n"
    if raw.endswith("\r"):
        return "\r"
    return ""
