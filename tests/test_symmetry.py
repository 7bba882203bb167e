import json

import mesh_fixtures
import numpy as np
import pytest

from binsight.cad.figures import diameter
from binsight.cad.parts import EXPECTED_SYMMETRY, build_part
from binsight.cad.symmetry import detect_symmetries, load_declared
from binsight.io.errors import BinsightError


def _detect(name):
    m = build_part(name)
    m.apply_translation(-(m.bounds[0] + m.bounds[1]) / 2)
    return m, detect_symmetries(m, diameter(m.vertices), 0.01, 64, 50_000, 0)


@pytest.mark.parametrize("name", ["gear", "nut", "bracket"])
def test_embedded_parts_have_their_known_symmetry(name):
    _, sym = _detect(name)
    assert sym.summary == EXPECTED_SYMMETRY[name]


def test_gear_group_is_twelve_rotations_about_its_axis():
    m, sym = _detect("gear")
    assert len(sym.discrete) == 11
    for T in sym.discrete:
        # Every element maps the surface onto itself.
        v = m.vertices @ T[:3, :3].T + T[:3, 3]
        _, d, _ = m.nearest.on_surface(v[::7])
        assert d.max() < 0.05
        assert np.allclose(T[:3, :3] @ [0, 0, 1], [0, 0, 1], atol=1e-9)


def test_nut_has_six_rotations_and_six_flips():
    _, sym = _detect("nut")
    dets = [np.trace(T[:3, :3]) for T in sym.discrete]
    flips = [t for t in dets if abs(t + 1) < 1e-6]  # a 180-degree rotation has trace -1
    assert len(sym.discrete) == 11 and len(flips) >= 6


def test_declared_symmetry_file_is_read_and_checked(tmp_path):
    T = np.eye(4)
    T[:3, :3] = [[-1, 0, 0], [0, -1, 0], [0, 0, 1]]
    good = tmp_path / "sym.json"
    good.write_text(json.dumps({"symmetries_discrete": [T.reshape(-1).tolist()],
                                "symmetries_continuous": [{"axis": [0, 0, 2], "offset": [0, 0, 0]}]}))
    sym = load_declared(good)
    assert len(sym.discrete) == 1 and sym.continuous[0]["axis"] == [0.0, 0.0, 1.0]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"symmetries_discrete": [[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0]]}))
    with pytest.raises(BinsightError, match=r"bad.json.*symmetries_discrete\[0\].*16"):
        load_declared(bad)
    scaled = tmp_path / "scaled.json"
    scaled.write_text(json.dumps({"symmetries_discrete": [(np.eye(4) * 2).reshape(-1).tolist()]}))
    with pytest.raises(BinsightError, match="not a proper rotation"):
        load_declared(scaled)


def _detect_mesh(m):
    m.apply_translation(-(m.bounds[0] + m.bounds[1]) / 2)
    return detect_symmetries(m, diameter(m.vertices), 0.01, 64, 50_000, 0)


def test_an_elbow_is_c2_about_its_bisector_though_no_principal_axis_is_reliable():
    sym = _detect_mesh(mesh_fixtures.elbow())
    assert sym.summary == "C2"
    axis, angle = _axis_angle(sym.discrete[0][:3, :3])
    assert abs(angle - 180) < 0.5
    assert abs(abs(axis @ np.array([1.0, 1.0, 0.0]) / np.sqrt(2)) - 1) < 1e-3  # the bisector


def test_a_threaded_hex_bolt_is_c6_by_its_head_not_c64():
    assert _detect_mesh(mesh_fixtures.threaded_hex_bolt()).summary == "C6"


def test_a_plain_washer_is_continuous_with_a_flip():
    sym = _detect_mesh(mesh_fixtures.washer())
    assert sym.summary.startswith("continuous about [0.000, 0.000, 1.000]") and sym.summary.endswith("+ flip")
    assert len(sym.continuous) == 1 and len(sym.discrete) == 1


def _axis_angle(R):
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    _, v = np.linalg.eigh(R + R.T)
    return v[:, -1], angle
