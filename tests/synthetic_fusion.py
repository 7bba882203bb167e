"""Synthetic bin-picking scenes for the rust_core tests and benchmarks.

An asymmetric three-box "bracket" (102 mm diameter) sampled with exact normals, 10 farthest-point
keypoints + the centre, cameras on a 50° cone at 600 mm, Gaussian heatmaps at the projected
keypoints and per-pixel keypoint votes with a given outlier ratio.
"""

import math

import numpy as np

K_CAM = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])


BOXES = [
    ((-40, -20, -10), (40, 20, 10)),
    ((20, -20, 10), (40, 0, 50)),
    ((-40, 20, -10), (-10, 35, 0)),
]


def bracket(n=12000, seed=0):
    """Surface samples and normals of an asymmetric three-box bracket (mm)."""
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    for bi, (lo, hi) in enumerate(BOXES):
        lo, hi = np.array(lo, float), np.array(hi, float)
        for ax in range(3):
            a1, a2 = (ax + 1) % 3, (ax + 2) % 3
            area = (hi[a1] - lo[a1]) * (hi[a2] - lo[a2])
            m = int(n * area / 20000)
            for side in (0, 1):
                p = lo + rng.random((m, 3)) * (hi - lo)
                p[:, ax] = lo[ax] if side == 0 else hi[ax]
                probe = p.copy()
                probe[:, ax] += -0.01 if side == 0 else 0.01
                keep = np.ones(m, bool)
                for bj, (lo2, hi2) in enumerate(BOXES):
                    if bj == bi:
                        continue
                    lo2, hi2 = np.array(lo2) + 1e-9, np.array(hi2) - 1e-9
                    for q in (p, probe):
                        keep &= ~np.all((q > lo2) & (q < hi2), axis=1)
                nn = np.zeros((m, 3))
                nn[:, ax] = -1 if side == 0 else 1
                pts.append(p[keep])
                nrm.append(nn[keep])
    return np.concatenate(pts), np.concatenate(nrm)


def fps_keypoints(points, k=10):
    idx = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return np.vstack([points[idx], points.mean(axis=0)])


def rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    x = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * x + (1 - math.cos(angle)) * x @ x


def cameras(n, target):
    cams = []
    for i in range(n):
        az = i / n * 2 * math.pi + 0.3
        el = math.radians(50)
        eye = target + 600 * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        z = (target - eye) / np.linalg.norm(target - eye)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        r_c2w = np.stack([x, y, z], axis=1)
        cams.append(
            {"cam_K": K_CAM.copy(), "cam_R_w2c": r_c2w.T, "cam_t_w2c": -r_c2w.T @ eye, "width": 640, "height": 480}
        )
    return cams


def gt_pose(yaw, t):
    return rot([0, 0, 1], yaw) @ rot([1, 0, 0], 0.4), np.asarray(t, float)


def detections(cams, points, normals, kps, poses, seed=0, pixels=60, outliers=0.3, sigma_px=3.0):
    """One detection per camera and object: Gaussian heatmaps, dense (P, K, 3) votes."""
    rng = np.random.default_rng(seed)
    dets = []
    for vi, cam in enumerate(cams):
        R, t = cam["cam_R_w2c"], cam["cam_t_w2c"]
        eye = -R.T @ t
        for Rg, tg in poses:
            kc = (kps @ Rg.T + tg) @ R.T + t
            uv = (kc @ K_CAM.T)[:, :2] / kc[:, 2:3]
            s = 2.0
            x0, y0 = np.floor(uv.min(0) - 25)
            w, h = np.ceil((uv.max(0) + 25 - [x0, y0]) / s).astype(int)
            a, b = np.meshgrid(np.arange(w), np.arange(h))
            u, v = x0 + (a + 0.5) * s - 0.5, y0 + (b + 0.5) * s - 0.5
            hm = np.exp(
                -((u[None] - uv[:, 0, None, None]) ** 2 + (v[None] - uv[:, 1, None, None]) ** 2) / (2 * sigma_px**2)
            )
            pw = points @ Rg.T + tg
            vis = np.einsum("ij,ij->i", normals @ Rg.T, eye - pw) > 0
            pc = pw[vis] @ R.T + t
            q = np.rint((pc @ K_CAM.T)[:, :2] / pc[:, 2:3]).astype(int)
            flat = q[:, 1] * 640 + q[:, 0]
            _, first = np.unique(flat, return_index=True)
            sel = first[rng.permutation(len(first))[:pixels]]
            n = len(sel)
            votes = kc[None] + rng.normal(0, 1.0, (n, len(kps), 3))
            bad = rng.random((n, len(kps))) < outliers
            votes[bad] = kc[-1] + (rng.random((bad.sum(), 3)) - 0.5) * 120
            dets.append(
                {
                    "view": vi,
                    "heatmaps": hm,
                    "crop": [x0, y0, s, s],
                    "candidates": votes,
                    "pixels": flat[sel],
                    "points": pc[sel],
                }
            )
    return dets


def add_error(Ra, ta, Rb, tb, pts):
    return float(np.linalg.norm((pts @ Ra.T + ta) - (pts @ Rb.T + tb), axis=1).mean())


def rot_err_deg(Ra, Rb):
    return math.degrees(math.acos(np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1, 1)))
