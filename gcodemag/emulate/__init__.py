"""A virtual printer for dry runs and tests: ``gcodemag emulate``."""

from gcodemag.emulate.config import EmulatorConfig, Faults
from gcodemag.emulate.printer import VirtualPrinter
from gcodemag.emulate.records import Accepted, CoilLogEntry, EmulatorStats, Executed

__all__ = ["Accepted", "CoilLogEntry", "EmulatorConfig", "EmulatorStats", "Executed", "Faults", "VirtualPrinter"]
