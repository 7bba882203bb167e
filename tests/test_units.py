"""Units on real files: inches, metres and millimetres from ../shared/cad."""

import pytest

from binsight.cad.intake import intake
from binsight.cad.units import decide_units
from binsight.config.schema import CadConfig
from binsight.io.errors import BinsightError


def _quiet(*_a, **_k):
    pass


@pytest.mark.parametrize(
    ("name", "units"),
    [
        ("angle_block.STL", "inch"),
        ("idler_riser.STL", "inch"),
        ("octagonal_pocket.stl", "m"),
        ("wrench_spark_plug_19.ply", "mm"),
        ("nozzle_l80.ply", "mm"),
    ],
)
def test_auto_units_on_real_files(shared_cad, name, units):
    res = intake(str(shared_cad / name), CadConfig(symmetry="none"), log=_quiet)
    assert res.units.units == units and res.units.inferred


def test_inch_file_is_scaled_to_mm(shared_cad):
    res = intake(str(shared_cad / "angle_block.STL"), CadConfig(symmetry="none"), log=_quiet)
    assert max(res.figures.bbox_size) == pytest.approx(1.352 * 25.4, rel=1e-3)


def test_ambiguous_extent_is_refused_and_asks_for_units(shared_cad):
    with pytest.raises(BinsightError, match=r"busted.STL.*ambiguous units.*--units"):
        intake(str(shared_cad / "busted.STL"), CadConfig(symmetry="none"), log=_quiet)


def test_declared_units_override_inference(shared_cad):
    res = intake(str(shared_cad / "busted.STL"), CadConfig(units="inch", symmetry="none"), log=_quiet)
    assert res.units.units == "inch" and not res.units.inferred
    assert max(res.figures.bbox_size) == pytest.approx(11.3847 * 25.4, rel=1e-3)


def test_implausible_extent_is_refused():
    with pytest.raises(BinsightError, match="no plausible part size"):
        decide_units(1e-6, "auto", (10.0, 600.0), "tiny.stl")
