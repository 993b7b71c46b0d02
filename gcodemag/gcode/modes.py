"""G90/G91 and M82/M83: whether the axes and E are relative, by each firmware's own rule."""

from __future__ import annotations

__all__ = ["EMode", "FIRMWARES"]


#: Firmwares whose E-mode rule :class:`EMode` models (a profile's ``firmware``).
FIRMWARES = ("marlin", "klipper", "reprapfirmware")


class EMode:
    """G90/G91 and M82/M83, and whether E is relative, exactly as each firmware decides it.

    - ``marlin`` (Marlin 2: ``Marlin/src/gcode/gcode.cpp`` sends G90/G91 to ``set_relative_mode``,
      ``gcode.h`` defines it and ``axis_is_relative``; ``units/M82_M83.cpp``): G90/G91 overwrite
      the whole ``axis_relative`` word, the E axis bit included, and clear the ``E_MODE_ABS`` /
      ``E_MODE_REL`` bits that M82/M83 set. E is relative if ``E_MODE_REL``, absolute if
      ``E_MODE_ABS``, else it follows the last G90/G91. So the later of G90/G91 and M82/M83
      wins: ``M82 G91`` makes E relative, ``M83 G90`` makes it absolute.
    - ``klipper`` (``klippy/extras/gcode_move.py``: ``cmd_G90``/``cmd_G91`` set ``absolute_coord``,
      ``cmd_M82``/``cmd_M83`` set ``absolute_extrude``, ``cmd_G1`` takes E as relative when
      ``not absolute_coord or not absolute_extrude``): G91 makes E relative whatever M82 said, G90
      gives back the M82/M83 state, and M83 keeps E relative under G90.
    - ``reprapfirmware`` (``src/GCodes/GCodes2.cpp``: G90/G91 set ``axesRelative`` only, M82/M83
      set ``drivesRelative``): G90/G91 never touch E.

    All three start absolute on every axis and E (Marlin's default ``AXIS_RELATIVE_MODES``).
    """

    __slots__ = ("firmware", "rel_xyz", "_e")

    def __init__(self, firmware: str = "marlin") -> None:
        if firmware not in FIRMWARES:
            raise ValueError(f"unknown firmware {firmware!r} (one of {', '.join(FIRMWARES)})")
        self.firmware = firmware
        self.rel_xyz = False
        #: marlin: None (follows G90/G91), True (E_MODE_REL) or False (E_MODE_ABS);
        #: klipper: not absolute_extrude; reprapfirmware: drivesRelative.
        self._e: bool | None = None if firmware == "marlin" else False

    def command(self, code: str) -> None:
        """Apply G90, G91, M82 or M83 (any other code is ignored)."""
        if code == "G90" or code == "G91":
            self.rel_xyz = code == "G91"
            if self.firmware == "marlin":
                self._e = None  # set_relative_mode() rewrites axis_relative: E_MODE bits cleared
        elif code == "M82" or code == "M83":
            self._e = code == "M83"

    @property
    def rel_e(self) -> bool:
        if self.firmware == "marlin":
            return self.rel_xyz if self._e is None else self._e
        if self.firmware == "klipper":
            return self.rel_xyz or bool(self._e)
        return bool(self._e)
