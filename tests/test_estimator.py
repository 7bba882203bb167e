"""The Estimator's plain parts: the captured views it reads, the thresholds it decides by."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synthetic_bop import make_dataset

from binsight.config.validate import ValidateConfig
from binsight.estimate.estimator import Thresholds, card_thresholds
from binsight.evaluate.scoring import operating_point
from binsight.io.bop_scene import View, capture_of, load_capture, load_scene
from binsight.io.errors import BinsightError


def test_the_accept_threshold_keeps_the_target_precision_with_the_most_recall():
    # Scores 0.9..0.5 with outcomes T T F T T: precision 1, 1, .67, .75, .8 at recall .2 .. 1 (5 truths).
    pr = {"thresholds": [0.9, 0.8, 0.7, 0.6, 0.5], "precision": [1.0, 1.0, 2 / 3, 0.75, 0.8],
          "recall": [0.2, 0.4, 0.4, 0.6, 0.8]}
    assert operating_point(pr, 0.99) == {"threshold": 0.8, "precision": 1.0, "recall": 0.4}
    assert operating_point(pr, 0.75)["threshold"] == 0.5
    assert operating_point({**pr, "precision": [0.5] * 5}, 0.9) is None and operating_point(None, 0.9) is None


def test_decisions_follow_the_thresholds_and_an_uncalibrated_run_accepts_nothing():
    th = Thresholds(accept=0.6, review=0.2)
    assert [th.decide(c) for c in (0.7, 0.6, 0.3, 0.1)] == ["accept", "accept", "review", "reject"]
    vc = ValidateConfig(min_confidence=0.05)
    bare = card_thresholds({}, vc)
    assert bare == Thresholds(None, 0.05) and bare.decide(0.99) == "review"
    assert card_thresholds({"thresholds": {"accept": 0.4, "review": 0.1}}, vc) == Thresholds(0.4, 0.1)
    with pytest.raises(ValueError, match="review_precision must not exceed accept_precision"):
        ValidateConfig(accept_precision=0.9, review_precision=0.95)


def test_a_capture_reads_a_scene_folder_without_ground_truth_as_the_test_scene_does(tmp_path):
    data = make_dataset(tmp_path / "d", n_scenes=1, n_views=2, split="test")
    sd = data / "test" / "000000"
    scene = load_scene(sd)
    for f in sd.glob("scene_gt*.json"):
        f.unlink()
    cap = load_capture(sd)
    assert (cap.scene_id, cap.width, cap.height, [v.im_id for v in cap.views]) == (0, 160, 128, [0, 1])
    assert np.array_equal(cap.rgb(1), scene.rgb(1)) and np.array_equal(cap.depth_mm(1), scene.depth_mm(1))
    assert cap.cameras()[1]["cam_R_w2c"] == pytest.approx(scene.cameras()[1]["cam_R_w2c"])
    cams = json.loads((sd / "scene_camera.json").read_text())
    del cams["1"]["cam_t_w2c"], cams["1"]["cam_R_w2c"]
    (sd / "scene_camera.json").write_text(json.dumps(cams))
    with pytest.raises(BinsightError) as e:
        load_capture(sd)
    assert e.value.field == "1.cam_R_w2c" and "scene_camera.json" in str(e.value)


def test_views_in_memory_make_a_capture_and_images_of_another_size_are_refused():
    K = np.array([[500.0, 0, 79.5], [0, 500.0, 63.5], [0, 0, 1]])
    view = View(0, K, np.eye(3), np.zeros(3), 1.0)
    rgb, depth = np.zeros((128, 160, 3), np.uint8), np.full((128, 160), 700.0)
    cap = capture_of([view, view], [rgb, rgb], [depth, depth])
    assert cap.depth_mm(1).dtype == np.float32 and cap.gray(0).shape == (128, 160)
    with pytest.raises(BinsightError) as e:
        capture_of([view, view], [rgb, rgb], [depth, depth[:100]])
    assert e.value.field == "views[1]"


def test_camera_errors_move_the_believed_poses_by_the_configured_amounts_and_repeat_by_seed():
    from binsight.config.validate import CameraErrorConfig
    from binsight.validate.camera_error import believed_views

    K = np.eye(3)
    R = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    views = [View(i, K, R, np.array([10.0, -5.0, 700.0]), 1.0) for i in range(200)]
    assert believed_views(views, CameraErrorConfig(), 3) is views

    def centre(v: View) -> np.ndarray:
        return -v.R_w2c.T @ v.t_w2c

    # A fixed hand-eye offset of 2 mm along the camera's x moves every camera centre 2 mm along it.
    he = believed_views(views[:1], CameraErrorConfig(hand_eye_mm=[2.0, 0.0, 0.0]), 3)[0]
    assert centre(he) - centre(views[0]) == pytest.approx(R.T @ [2.0, 0, 0])
    noisy = believed_views(views, CameraErrorConfig(translation_mm=1.0, rotation_deg=0.2), 3)
    shifts = np.array([centre(b) - centre(v) for b, v in zip(noisy, views, strict=True)])
    angles = np.degrees([np.arccos(np.clip((np.trace(b.R_w2c @ v.R_w2c.T) - 1) / 2, -1, 1))
                         for b, v in zip(noisy, views, strict=True)])
    assert shifts.std(axis=0) == pytest.approx([1.0, 1.0, 1.0], rel=0.2)
    assert np.mean(angles) == pytest.approx(0.2 * np.sqrt(8 / np.pi), rel=0.15)  # chi with 3 dof, std 0.2
    again = believed_views(views, CameraErrorConfig(translation_mm=1.0, rotation_deg=0.2), 3)
    assert all(np.array_equal(a.t_w2c, b.t_w2c) for a, b in zip(noisy, again, strict=True))


def test_the_estimator_refines_a_part_nearly_of_revolution_from_turns_about_its_axis_and_others_from_none():
    import trimesh

    import rust_core
    from binsight.cad.symmetry import about_point, rotation
    from binsight.estimate.estimator import Estimator
    from binsight.estimate.part import ObjectModel

    def part(mesh: trimesh.Trimesh, symmetries: dict) -> ObjectModel:
        pts, fi = trimesh.sample.sample_surface_even(mesh, 2000, seed=0)
        return ObjectModel(1, 44.0, pts[:8], pts, rust_core.ModelIndex(pts, mesh.face_normals[fi]), symmetries,
                           "add_sym", mesh)

    c4 = {"symmetries_discrete": [about_point(rotation(np.array([0.0, 0.0, 1.0]), k * np.pi / 2), np.zeros(3))
                                  .reshape(-1).tolist() for k in (1, 2, 3)], "symmetries_continuous": []}
    studs = [trimesh.creation.box(extents=(2.0, 2.0, 2.0)).apply_translation((15.0 * np.cos(a), 15.0 * np.sin(a), 0))
             for a in np.arange(4) * np.pi / 2]
    nozzle = trimesh.util.concatenate([trimesh.creation.cylinder(radius=15.0, height=30.0, sections=96), *studs])
    vc = ValidateConfig()
    turns = Estimator(None, part(nozzle, c4), vc, log=lambda *_: None).turns
    assert turns.shape == (vc.depth_refine.axis_turns - 1, 4, 4)
    block = trimesh.creation.box(extents=(40.0, 40.0, 10.0))
    assert Estimator(None, part(block, c4), vc, log=lambda *_: None).turns is None
    off = vc.model_copy(update={"depth_refine": vc.depth_refine.model_copy(update={"axis_turns": 0})})
    assert Estimator(None, part(nozzle, c4), off, log=lambda *_: None).turns is None


def test_the_estimator_refines_a_part_with_continuous_symmetry_also_from_moves_along_its_axis():
    import trimesh

    import rust_core
    from binsight.estimate.estimator import Estimator
    from binsight.estimate.part import ObjectModel

    pipe = trimesh.creation.annulus(r_min=15.0, r_max=21.0, height=300.0)
    pts, fi = trimesh.sample.sample_surface_even(pipe, 2000, seed=0)
    axis = {"symmetries_discrete": [], "symmetries_continuous": [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]}
    obj = ObjectModel(1, 303.0, pts[:8], pts, rust_core.ModelIndex(pts, pipe.face_normals[fi]), axis, "add_sym", pipe)
    vc = ValidateConfig()
    turns = Estimator(None, obj, vc, log=lambda *_: None).turns
    assert turns.shape == (2 * len(vc.depth_refine.axis_shift_fractions), 4, 4)
    np.testing.assert_allclose(np.abs(turns[:, 2, 3]),
                               np.repeat(vc.depth_refine.axis_shift_fractions, 2) * 303.0)
    off = vc.model_copy(update={"depth_refine": vc.depth_refine.model_copy(update={"axis_shift_fractions": []})})
    assert Estimator(None, obj, off, log=lambda *_: None).turns is None
