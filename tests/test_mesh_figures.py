import itertools

import numpy as np
import trimesh

from binsight.cad.figures import diameter, farthest_point_sampling
from binsight.cad.keypoints import keypoints
from binsight.cad.parts import build_part


def test_diameter_equals_brute_force_over_all_vertex_pairs():
    rng = np.random.default_rng(3)
    for _ in range(5):
        pts = rng.normal(size=(300, 3)) * [30, 10, 5]
        brute = max(np.linalg.norm(a - b) for a, b in itertools.combinations(pts, 2))
        assert abs(diameter(pts) - brute) < 1e-9


def test_diameter_of_the_embedded_nut_matches_brute_force():
    m = build_part("nut")
    v = m.vertices
    brute = np.sqrt(((v[:, None] - v[None]) ** 2).sum(-1).max())
    assert abs(diameter(v) - brute) < 1e-9


def test_fps_each_pick_is_the_farthest_from_those_before():
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(2000, 3))
    idx = farthest_point_sampling(pts, 10)
    assert len(set(idx.tolist())) == 10
    for k in range(1, 10):
        chosen = pts[idx[:k]]
        d = np.linalg.norm(pts[:, None] - chosen[None], axis=-1).min(1)
        assert d[idx[k]] == d.max()


def test_fps_keypoints_are_spread_wider_than_random_ones():
    m = build_part("bracket")
    kp = keypoints(m, 10, 20_000, 0)
    assert kp.shape == (11, 3)
    assert np.allclose(kp[-1], 0.0)  # centre last
    fps_min = min(np.linalg.norm(a - b) for a, b in itertools.combinations(kp[:-1], 2))
    rng = np.random.default_rng(0)
    samples, _ = trimesh.sample.sample_surface(m, 20_000, seed=0)
    rand_mins = []
    for _ in range(20):
        r = samples[rng.choice(len(samples), 10, replace=False)]
        rand_mins.append(min(np.linalg.norm(a - b) for a, b in itertools.combinations(r, 2)))
    assert fps_min > np.max(rand_mins)


def test_keypoints_are_deterministic_for_a_seed():
    m = build_part("gear")
    assert np.array_equal(keypoints(m, 10, 5000, 7), keypoints(m, 10, 5000, 7))
