"""A virtual printer for dry runs and tests: ``gcodemag emulate``."""

from gcodemag.emulate.printer import (
    Accepted,
    CoilLogEntry,
    EmulatorConfig,
    EmulatorStats,
    Executed,
    Faults,
    VirtualPrinter,
)

__all__ = ["Accepted", "CoilLogEntry", "EmulatorConfig", "EmulatorStats", "Executed", "Faults", "VirtualPrinter"]
