"""Inputs that are not G-code text, refused with a message that says what to do.

A mesh passed where G-code belongs is the commonest first mistake (it needs slicing); binary G-code
(PrusaSlicer 2.7+) needs a setting switched off; anything holding NUL bytes is not text. Each is
recognised from the first :data:`HEAD_BYTES` bytes of the file, before a line is read, rather than
read as a file with 0 moves.
"""

from __future__ import annotations

from gcodemag.errors import InputError

__all__ = ["BINARY_MAGIC", "HEAD_BYTES", "mesh_kind", "refuse_non_gcode"]

BINARY_MAGIC = b"GCDE"
#: how much of a file's start is looked at
HEAD_BYTES = 4096


def mesh_kind(head: bytes) -> str | None:
    """The kind of mesh file ``head`` begins, or None: a mesh passed where G-code belongs is the
    commonest first mistake (it needs slicing), and should say so rather than read as 0 moves."""
    text = head.lstrip()[:512].lower()
    if text.startswith(b"solid") and b"facet" in head.lower():
        return "an ASCII STL mesh"
    if text.startswith(b"<?xml") and b"<amf" in text:
        return "an AMF mesh"
    if any(ln.startswith(b"v ") for ln in head.splitlines()[:64]) and b"\nf " in head:
        return "an OBJ mesh"
    if head.startswith(b"ply\n") or head.startswith(b"ply\r\n"):
        return "a PLY mesh"
    if head.startswith(b"PK\x03\x04") and b"3D/3dmodel.model" in head:
        return "a 3MF project"
    if b"\x00" in head and len(head) >= 84:
        n = int.from_bytes(head[80:84], "little")
        # binary STL: an 80-byte header, a count, 50 bytes a triangle; the first normal is a unit vector
        import struct
        nx, ny, nz = struct.unpack("<3f", head[84:96]) if len(head) >= 96 else (0.0, 0.0, 1.0)
        if n > 0 and abs(nx * nx + ny * ny + nz * nz - 1.0) < 1e-3 or (n > 0 and nx == ny == nz == 0.0):
            return "a binary STL mesh"
    return None


def refuse_non_gcode(head: bytes, name: str) -> None:
    """Raise :class:`InputError` if ``head`` (a file's first bytes) begins a mesh, binary G-code or
    anything holding NUL bytes."""
    mesh = mesh_kind(head)
    if mesh is not None:
        raise InputError(f"this is {mesh}, not G-code: slice it first (PrusaSlicer, Cura, OrcaSlicer, ...) "
                         "and give gcodemag the G-code the slicer exports", file=name)
    if head.startswith(BINARY_MAGIC):
        raise InputError(
            "this is binary G-code (.bgcode, PrusaSlicer 2.7+), which gcodemag cannot read; in "
            "PrusaSlicer switch off Printer Settings > General > Firmware > 'Supports binary G-code' "
            "(binary_gcode = 0) and export again", file=name)
    if b"\x00" in head[:HEAD_BYTES]:
        raise InputError("this does not look like G-code text (it contains NUL bytes)", file=name)
