"""What the tool-change clean-up removed or changed, for the warnings and the JSON report."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

__all__ = ["RemovedBlock", "CleanReport", "TOWER_SETTINGS"]

#: Where each slicer switches its wipe/prime tower off (quoted in the warning).
TOWER_SETTINGS = {
    "prusaslicer": "PrusaSlicer/SuperSlicer: Print Settings > Multiple Extruders > Wipe tower "
                   "(wipe_tower = 0)",
    "orca": "OrcaSlicer/BambuStudio: Prime tower > Enable (enable_prime_tower = 0)",
    "cura": "Cura: Dual extrusion > Enable Prime Tower (prime_tower_enable = false)",
}


@dataclass(slots=True)
class RemovedBlock:
    """A run of input lines the cleaner removed (or shortened/rewrote)."""

    first_line: int
    last_line: int
    reason: str
    excerpt: str
    lines: int = 0           # input lines removed or changed
    e_mm: float = 0.0        # filament the removed lines would have moved (negative: retraction)
    action: str = "removed"  # "removed", "shortened" (an E move cut to the length kept) or "rewritten"


@dataclass
class CleanReport:
    """What :class:`ToolChangeCleaner` did; ``blocks`` in file order."""

    blocks: list[RemovedBlock] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    tool_changes: int = 0
    lines_removed: int = 0
    lines_inserted: int = 0
    wipe_tower: bool = False

    def counts(self) -> dict[str, int]:
        """Blocks per reason (reason text up to its first parenthesis)."""
        out: dict[str, int] = {}
        for b in self.blocks:
            key = b.reason.split(" (")[0]
            out[key] = out.get(key, 0) + 1
        return out

    def summary(self) -> str:
        """One line for the warnings; the blocks themselves go to the JSON report."""
        counts = ", ".join(f"{n} {what}" for what, n in self.counts().items())
        return (f"one nozzle: removed {len(self.blocks)} blocks ({counts or 'none'}): "
                f"{self.lines_removed} lines removed, {self.lines_inserted} inserted, tool changes "
                f"{self.tool_changes}; the blocks and their lines are in --report under tool_cleanup")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["counts"] = self.counts()
        return d
