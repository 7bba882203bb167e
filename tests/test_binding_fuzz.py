"""The binding's argument parsing under fuzzed arguments (hypothesis): every rust_core function, from a
valid call with one argument, one dict entry or one keyword replaced by an arbitrary value (arrays of any
shape and dtype with NaN and inf, None, strings, nested lists, dicts), returns or raises ValueError or
TypeError (OverflowError naming the argument for a negative count); never another exception, a process
crash, or a Rust panic (a RuntimeError saying 'internal error')."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from synthetic_fusion import K_CAM, bracket, cameras, detections, fps_keypoints, gt_pose

import rust_core

# Per function; derandomized, so make test replays the same inputs every run. A longer hunt:
# BINDING_FUZZ_EXAMPLES=5000 pytest tests/test_binding_fuzz.py
EXAMPLES = int(os.environ.get("BINDING_FUZZ_EXAMPLES", "120"))

_specials = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e300, 5e-324])
_floats = st.one_of(_specials, st.floats(-1e4, 1e4), st.floats(allow_nan=True, allow_infinity=True))
_shapes = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)
_arrays = st.one_of(
    hnp.arrays(np.float64, _shapes, elements=_floats),
    hnp.arrays(np.float32, _shapes, elements=st.one_of(_specials.filter(lambda v: abs(v) != 1e300 and v != 5e-324),
                                                       st.floats(-1e4, 1e4, width=32))),
    hnp.arrays(np.int64, hnp.array_shapes(min_dims=1, max_dims=2, min_side=0, max_side=5),
               elements=st.integers(-(2**40), 2**40)),
    hnp.arrays(np.bool_, hnp.array_shapes(min_dims=1, max_dims=2, max_side=5)),
)
_scalars = st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70), _floats, st.text(max_size=8))
VALUES = st.recursive(st.one_of(_scalars, _arrays),
                      lambda inner: st.one_of(st.lists(inner, max_size=4),
                                              st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=8)


def _scene():
    pts, normals = bracket(n=600)
    kps = fps_keypoints(pts, k=4)
    kps = np.vstack([kps, pts.mean(0)])
    cams = cameras(2, np.zeros(3))
    poses = [gt_pose(0.3, [0.0, 0.0, 0.0])]
    dets = detections(cams, pts, normals, kps, poses, pixels=8)
    return pts, normals, kps, cams, dets, poses


PTS, NORMALS, KPS, CAMS, DETS, POSES = _scene()
MODEL = rust_core.ModelIndex(PTS, NORMALS)
R0, T0 = POSES[0]
CUBE_V = np.array([[x, y, z] for x in (-10, 10) for y in (-10, 10) for z in (490, 510)], float)
CUBE_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1]], np.int64)
DEPTH = np.full((24, 32), 500.0)
VIEW = {"cam_K": K_CAM, "cam_R_w2c": np.eye(3), "cam_t_w2c": np.zeros(3), "depth": DEPTH, "gray": DEPTH}
INFO = {"diameter": 40.0, "symmetries_discrete": [np.eye(4).ravel().tolist()],
        "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
R2, T2 = np.stack([R0, R0]), np.stack([T0, T0 + 1.0])

# name -> (function, positional arguments, keyword arguments) of one valid call each.
CALLS = {
    "rasterize": (rust_core.rasterize, [[(CUBE_V, CUBE_F)], K_CAM, 32, 24], {"amodal": True}),
    "project_points": (rust_core.project_points, [PTS[:5], K_CAM, np.eye(3), np.zeros(3)], {}),
    "depth_to_cloud": (rust_core.depth_to_cloud, [DEPTH, K_CAM, np.eye(3), np.zeros(3)],
                       {"mask": DEPTH > 0, "depth_scale": 1.0, "min_depth": 0.0, "max_depth": 900.0}),
    "kabsch": (rust_core.kabsch, [PTS[:6], PTS[:6] + 1.0], {"weights": np.ones(6)}),
    "ModelIndex": (rust_core.ModelIndex, [PTS[:50], NORMALS[:50]], {}),
    "icp": (rust_core.icp, [MODEL, PTS[:80] @ R0.T + T0, R0, T0], {"max_iterations": 5, "kernel": "tukey"}),
    "associate_detections": (rust_core.associate_detections, [CAMS, DETS], {"assoc_radius": 10.0}),
    "keypoint_uncertainty": (rust_core.keypoint_uncertainty, [CAMS, DETS, [0, 1], KPS, np.arange(len(KPS))],
                             {"eps": 1e-4, "views": "all"}),
    "ransac_pose": (rust_core.ransac_pose, [CAMS, DETS, [0, 1], KPS],
                    {"params": rust_core.PoseParams(iterations=20)}),
    "estimate_poses": (rust_core.estimate_poses, [CAMS, DETS, KPS, MODEL],
                       {"params": rust_core.PoseParams(iterations=20, max_iterations=3),
                        "twins": np.eye(4)[None], "groups": None}),
    "PoseParams": (rust_core.PoseParams, [], {"iterations": 10, "kernel": "huber", "views": "all"}),
    "DepthRefineParams": (rust_core.DepthRefineParams, [], {"iterations": 3, "edge_weight": 0.5}),
    "refine_depth": (rust_core.refine_depth, [[VIEW], CUBE_V, CUBE_F, [(np.eye(3), np.zeros(3))]],
                     {"params": rust_core.DepthRefineParams(iterations=2, edge_weight=0.5)}),
    "confidence": (rust_core.confidence, [np.ones(3), np.ones(3), np.ones(3)], {"w_kp": 1.0}),
    "fit_confidence": (rust_core.fit_confidence, [np.ones(4), np.ones(4), np.ones(4), np.array([1, 0, 1, 0.0])],
                       {"target_precision": 0.9}),
    "symmetry_transforms": (rust_core.symmetry_transforms, [INFO], {"max_sym_disc_step": 0.1}),
    "pose_errors": (rust_core.pose_errors, [R0, T0, R0, T0 + 1.0, PTS[:20]], {"symmetries": None}),
    "match_poses": (rust_core.match_poses, [np.array([0.9, 0.5]), np.ones((2, 2)), 2.0], {}),
    "evaluate_scene": (rust_core.evaluate_scene, [R2, T2, np.array([0.9, 0.4]), R2, T2, PTS[:20], 40.0],
                       {"error_type": "adi"}),
    "error_matrix": (rust_core.error_matrix, [R2, T2, R2, T2, PTS[:20]],
                     {"error_type": "mspd", "cap": 50.0, "K": K_CAM}),
    "precision_recall": (rust_core.precision_recall, [np.array([0.9, 0.4]), np.array([True, False]), 2], {}),
}


@st.composite
def mutated(draw, name):
    """The valid call of `name` with one argument, dict entry or keyword replaced, dropped or added."""
    fn, args, kwargs = CALLS[name]
    args, kwargs = list(args), dict(kwargs)
    where = draw(st.sampled_from(["arg", "kwarg", "entry", "new kwarg"]) if args else st.just("kwarg"))
    value = draw(VALUES)
    if where == "arg":
        args[draw(st.integers(0, len(args) - 1))] = value
    elif where == "kwarg" and kwargs:
        kwargs[draw(st.sampled_from(sorted(kwargs)))] = value
    elif where == "entry":
        i = draw(st.integers(0, len(args) - 1))
        dicts = args[i] if isinstance(args[i], list) and args[i] and isinstance(args[i][0], dict) else None
        if dicts is None:
            args[i] = value
        else:
            j = draw(st.integers(0, len(dicts) - 1))
            entry = dict(dicts[j])
            key = draw(st.sampled_from(sorted(entry)))
            if draw(st.booleans()):
                entry[key] = value
            else:
                del entry[key]
            args[i] = [*dicts[:j], entry, *dicts[j + 1:]]
    else:
        kwargs[draw(st.text(min_size=1, max_size=6))] = value
    return fn, args, kwargs


def _call_is_refused_or_answered(fn, args, kwargs) -> None:
    try:
        fn(*args, **kwargs)
    except (ValueError, TypeError) as e:
        assert "internal error" not in str(e), f"a Rust panic: {e}"
    except OverflowError as e:  # pyo3's refusal of a negative or huge count, naming the argument in a note
        assert any("while processing" in n for n in getattr(e, "__notes__", [])), e
    except RuntimeError as e:  # the panic guard's; anything else here is a bug too
        pytest.fail(f"{fn.__name__}: {e}")


@pytest.mark.parametrize("name", sorted(CALLS))
def test_the_valid_call_works(name):
    fn, args, kwargs = CALLS[name]
    fn(*args, **kwargs)


@pytest.mark.parametrize("name", sorted(CALLS))
def test_a_fuzzed_argument_is_answered_or_refused_with_value_or_type_error_never_a_panic(name):
    @settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(mutated(name))
    def run(call):
        _call_is_refused_or_answered(*call)

    run()


def test_values_include_the_specials_a_damaged_file_brings():
    # The strategy reaches NaN and inf in arrays (what a damaged scene_gt.json or depth PNG gives).
    seen = set()

    @settings(max_examples=300, derandomize=True, database=None)
    @given(_arrays)
    def look(a):
        if a.dtype.kind == "f" and a.size:
            seen.update({"nan"} if np.isnan(a).any() else set())
            seen.update({"inf"} if np.isinf(a).any() else set())

    look()
    assert seen == {"nan", "inf"}
    assert math.isfinite(K_CAM[0, 0])
