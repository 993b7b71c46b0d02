"""What streaming needs from a printer profile, as plain values (no profile machinery).

:func:`stream_profile_from` adapts a :class:`gcodemag.profiles.Profile`; a caller without profiles
(a notebook, a test) builds a :class:`StreamProfile` directly.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from gcodemag.coil import DEFAULT_COIL_COMMANDS
from gcodemag.stream.link import DEFAULT_LONG_COMMANDS

__all__ = ["StreamProfile", "stream_profile_from", "DEFAULT_STREAM_PROFILE"]


@dataclass(frozen=True, slots=True)
class StreamProfile:
    """What streaming needs from a printer profile, as plain values.

    ``coil_commands`` are the profile's templates (``{duty}``, ``{duty_r}``, ``[variables]`` names),
    ``coil_variables`` its ``[variables]``; ``name`` is what the file's header calls the profile.
    """

    coil_commands: Mapping[str, Sequence[str]]
    cancel_script: tuple[str, ...]
    dialect: str = "marlin"
    command_buffer: int = 4
    max_line_bytes: int = 96
    long_commands: frozenset[str] = DEFAULT_LONG_COMMANDS
    coil_variables: Mapping[str, object] = field(default_factory=dict)
    name: str | None = None


DEFAULT_STREAM_PROFILE = StreamProfile(DEFAULT_COIL_COMMANDS, ("M104 S0", "M140 S0", "M107", "M84"))


def stream_profile_from(profile) -> StreamProfile:
    """Adapt a :class:`gcodemag.profiles.Profile` (its ``[coil]`` templates n/s/off, ``[variables]``,
    and a ``["stream"]`` section holding cancel, dialect, command_buffer, max_line_bytes)."""
    section = profile["stream"]
    coil = profile["coil"]
    return StreamProfile(
        coil_commands={state: tuple(coil[key]) for state, key in (("N", "n"), ("S", "s"), ("off", "off"))},
        coil_variables=dict(profile["variables"]),
        cancel_script=tuple(section["cancel"]), dialect=section["dialect"],
        command_buffer=int(section["command_buffer"]), max_line_bytes=int(section["max_line_bytes"]),
        name=getattr(profile, "name", None))
