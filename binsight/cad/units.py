"""Units of a CAD file: declared, or inferred from its extent when only one unit gives a plausible part."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from binsight.io.errors import BinsightError

SCALE_TO_MM = {"mm": 1.0, "inch": 25.4, "m": 1000.0}


@dataclass(frozen=True)
class UnitDecision:
    units: str
    scale_to_mm: float
    inferred: bool
    reason: str


def decide_units(
    extent: float, declared: str, plausible_mm: tuple[float, float], file: str | Path
) -> UnitDecision:
    """`extent` is the largest side of the bounding box in file units."""
    if declared != "auto":
        if declared not in SCALE_TO_MM:
            raise BinsightError(
                f"unknown units '{declared}' (allowed: auto, {', '.join(SCALE_TO_MM)})", file=file, field="units"
            )
        s = SCALE_TO_MM[declared]
        return UnitDecision(declared, s, False, f"declared {declared}: largest side {extent * s:.3f} mm")
    lo, hi = plausible_mm
    fits = [u for u, s in SCALE_TO_MM.items() if lo <= extent * s <= hi]
    sizes = ", ".join(f"{extent * s:.4g} mm as {u}" for u, s in SCALE_TO_MM.items())
    if len(fits) == 1:
        u = fits[0]
        return UnitDecision(
            u,
            SCALE_TO_MM[u],
            True,
            f"inferred {u}: largest side {extent:.4g} file units is a plausible part only as {u} "
            f"({sizes}; plausible {lo:g}-{hi:g} mm)",
        )
    if not fits:
        raise BinsightError(
            f"cannot infer units: largest side {extent:.4g} file units is no plausible part size "
            f"({sizes}; plausible {lo:g}-{hi:g} mm); pass --units mm|m|inch",
            file=file,
            field="units",
        )
    raise BinsightError(
        f"ambiguous units: largest side {extent:.4g} file units could be {' or '.join(fits)} "
        f"({sizes}); pass --units {'|'.join(fits)}",
        file=file,
        field="units",
    )
