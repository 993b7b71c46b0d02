"""A virtual printer for dry runs and tests: ``gcodemag emulate``."""

from gcodemag.emulate.printer import (
    Accepted,
    CoilEvent,
    EmulatorConfig,
    EmulatorStats,
    Executed,
    Faults,
    VirtualPrinter,
)

__all__ = ["Accepted", "CoilEvent", "EmulatorConfig", "EmulatorStats", "Executed", "Faults", "VirtualPrinter"]
