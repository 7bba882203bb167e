"""Symmetries of a part in BOP form: detected (rotations Cn about candidate axes, continuous
rotations, 180-degree flips) or declared by the user in a JSON file.

A rotation T is a symmetry when the surface moved by T lies on the surface again, within a
tolerance relative to the diameter. Distances are measured from a second, independent surface
sampling to a dense one, and compared with the same figure for the identity (sampling noise).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from binsight.cad.figures import surface_samples
from binsight.io.errors import BinsightError


@dataclass
class Symmetries:
    discrete: list[np.ndarray] = field(default_factory=list)  # 4x4 model->model, mm, no identity
    continuous: list[dict[str, list[float]]] = field(default_factory=list)  # BOP axis/offset
    summary: str = "none"

    def to_bop(self) -> dict[str, list]:
        out: dict[str, list] = {}
        if self.discrete:
            out["symmetries_discrete"] = [[float(x) for x in m.reshape(-1)] for m in self.discrete]
        if self.continuous:
            out["symmetries_continuous"] = self.continuous
        return out


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def about_point(R: np.ndarray, c: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = c - R @ c
    return T


class _Tester:
    def __init__(self, mesh: trimesh.Trimesh, diameter: float, tol_rel: float, samples: int, seed: int):
        dense = surface_samples(mesh, max(samples, 50_000), seed)
        self.tree = cKDTree(dense)
        self.test = surface_samples(mesh, 6000, seed + 1)
        self.quick = self.test[:800]
        self.tol = tol_rel * diameter
        d = self.tree.query(self.test)[0]
        self.mean0 = float(d.mean())
        self.q0 = float(np.quantile(d, 0.998))
        self.quick_max0 = float(d[:800].max())

    def error(self, T: np.ndarray, pts: np.ndarray | None = None) -> tuple[float, float]:
        pts = self.test if pts is None else pts
        q = pts @ T[:3, :3].T + T[:3, 3]
        d = self.tree.query(q)[0]
        return float(d.mean()), float(np.quantile(d, 0.998))

    def capped(self, T: np.ndarray) -> float:
        """Mean distance of the quick points, each capped at 10 tolerances: cheap for far-off turns,
        whose uncapped nearest-neighbour queries are slow."""
        q = self.quick @ T[:3, :3].T + T[:3, 3]
        cap = 10 * self.tol
        return float(np.minimum(self.tree.query(q, distance_upper_bound=cap)[0], cap).mean())

    def passes(self, T: np.ndarray) -> bool:
        # Cheap rejection first: most candidate rotations are far from symmetric.
        q = self.quick @ T[:3, :3].T + T[:3, 3]
        if float(np.median(self.tree.query(q)[0])) > self.mean0 + self.tol:
            return False
        mean, q998 = self.error(T)
        # The high quantile catches small asymmetric features (a hole, a notch); the mean catches
        # shapes that are nearly, but not, symmetric everywhere.
        return q998 <= self.q0 + self.tol and mean <= self.mean0 + 0.5 * self.tol


def _candidate_axes(pts: np.ndarray) -> list[np.ndarray]:
    """Model axes first (CAD parts are usually drawn aligned, and then the axes are exact), then the
    principal axes of the surface."""
    cov = np.cov((pts - pts.mean(axis=0)).T)
    _, vecs = np.linalg.eigh(cov)
    axes: list[np.ndarray] = []
    for a in [*np.eye(3), *vecs.T]:
        a = a / np.linalg.norm(a)
        if all(abs(float(a @ b)) < np.cos(np.radians(2.0)) for b in axes):
            axes.append(a)
    return axes


def _closure(gens: list[np.ndarray], limit: int = 256) -> list[np.ndarray]:
    """All elements of the finite group the generators span, identity excluded."""
    group = [np.eye(4)]

    def known(m: np.ndarray) -> bool:
        return any(np.abs(m - g).max() < 1e-6 * max(1.0, float(np.abs(g[:3, 3]).max())) for g in group)

    frontier = list(gens)
    while frontier and len(group) < limit:
        m = frontier.pop()
        if known(m):
            continue
        group.append(m)
        frontier.extend(m @ g for g in list(group))
    return group[1:]


def _perpendicular(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.eye(3)[int(np.argmin(np.abs(a)))]
    u = np.cross(a, ref)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def _order(tester: _Tester, a: np.ndarray, c: np.ndarray, max_order: int) -> int:
    """Largest n such that every rotation by 2*pi*k/n about (a, c) is a symmetry; 1 if none;
    0 for a continuous symmetry."""
    for n in range(max_order, 1, -1):
        # Every k, not a sample of them: small turns of a small feature (a hex head on a long bolt)
        # stay within the tolerance, so C64 would pass k = 1, 2, n/2 where only C6 is true.
        if not all(tester.passes(about_point(rotation(a, 2 * np.pi * k / n), c)) for k in range(1, n)):
            continue
        if n == max_order:
            odd = (2 * np.pi * 0.1234567, 2 * np.pi * 0.3819660)
            if all(tester.passes(about_point(rotation(a, t), c)) for t in odd):
                return 0
        return n
    return 1


def _free_directions(pts: np.ndarray, rel: float = 0.05) -> np.ndarray:
    """Directions a symmetry axis may take that are no principal axis: a rotation symmetry keeps the
    second moments, so its axis is a principal axis unless two moments are (nearly) equal; then it
    may lie anywhere in their plane (a bent tube's bisector), or anywhere when all three are."""
    vals, vecs = np.linalg.eigh(np.cov((pts - pts.mean(axis=0)).T))
    close = [abs(vals[i] - vals[j]) <= rel * vals[2] for i, j in ((0, 1), (1, 2))]
    if all(close):
        i = np.arange(2000) + 0.5  # a Fibonacci half-sphere: a turn about -a is the turn about a
        z, phi = i / 2000, np.pi * (1 + 5**0.5) * i
        return np.c_[np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z]
    if not any(close):
        return np.zeros((0, 3))
    u, w = (vecs[:, 0], vecs[:, 1]) if close[0] else (vecs[:, 1], vecs[:, 2])
    t = np.radians(np.arange(0.0, 180.0, 0.5))
    return np.cos(t)[:, None] * u + np.sin(t)[:, None] * w


def _half_turn_axis(tester: _Tester, pts: np.ndarray, c: np.ndarray) -> np.ndarray | None:
    """An axis through c among the free directions about which a 180-degree turn is a symmetry."""
    dirs = _free_directions(pts)
    if not len(dirs):
        return None
    errs = [tester.capped(about_point(rotation(d, np.pi), c)) for d in dirs]
    best = dirs[int(np.argmin(errs))]
    u, w = _perpendicular(best)
    grid = [best + np.tan(np.radians(x)) * u + np.tan(np.radians(y)) * w
            for x in np.linspace(-1.5, 1.5, 7) for y in np.linspace(-1.5, 1.5, 7)]
    grid = [g / np.linalg.norm(g) for g in grid]
    a = grid[int(np.argmin([tester.capped(about_point(rotation(g, np.pi), c)) for g in grid]))]
    return a if tester.passes(about_point(rotation(a, np.pi), c)) else None


def _flip(tester: _Tester, a: np.ndarray, c: np.ndarray, period: float) -> np.ndarray | None:
    """A 180-degree rotation about an axis through c perpendicular to a, if one is a symmetry.

    For n >= 3 the in-plane principal axes are arbitrary, so the directions are scanned.
    """
    u, w = _perpendicular(a)

    def flip_at(t: float) -> np.ndarray:
        return about_point(rotation(np.cos(t) * u + np.sin(t) * w, np.pi), c)

    coarse = np.radians(np.arange(0.0, np.degrees(period), 1.0))
    errs = [tester.error(flip_at(t), tester.quick)[0] for t in coarse]
    best = float(coarse[int(np.argmin(errs))])
    fine = best + np.radians(np.linspace(-1.0, 1.0, 41))
    t = float(fine[int(np.argmin([tester.error(flip_at(t))[0] for t in fine]))])
    T = flip_at(t)
    return T if tester.passes(T) else None


def detect_symmetries(
    mesh: trimesh.Trimesh, diameter: float, tol_rel: float, max_order: int, samples: int, seed: int
) -> Symmetries:
    """Rotations about the axis of highest order (Cn or continuous), plus one perpendicular flip
    (Dn, flipped cylinders). Polyhedral groups (cubes) are out of scope: declare them in a file."""
    tester = _Tester(mesh, diameter, tol_rel, samples, seed)
    pts = surface_samples(mesh, 20_000, seed + 2)
    c = np.asarray(mesh.center_mass) if mesh.is_watertight else pts.mean(axis=0)
    orders = [(_order(tester, a, c, max_order), a) for a in _candidate_axes(pts)]
    # Continuous beats any finite order; among finite orders the highest wins.
    n, a = max(orders, key=lambda o: (o[0] == 0, o[0]))
    if n == 1:
        turn = _half_turn_axis(tester, pts, c)
        if turn is not None:
            n, a = 2, turn
    gens: list[np.ndarray] = []
    continuous: list[dict[str, list[float]]] = []
    if n == 0:
        continuous.append({"axis": [float(x) for x in a], "offset": [float(x) for x in c]})
    elif n >= 2:
        gens.append(about_point(rotation(a, 2 * np.pi / n), c))
    # Without any rotation a flip would already have been found as order 2.
    flip = _flip(tester, a, c, np.pi if n == 0 else np.pi / n) if n != 1 else None
    if flip is not None:
        gens.append(flip)
    discrete = _closure(gens) if gens else []
    if n == 0:
        summary = "continuous about [" + ", ".join(f"{x:.3f}" for x in a) + "]"
        if flip is not None:
            summary += " + flip"
    elif n == 1:
        summary = "none"
    else:
        summary = f"D{n}" if flip is not None else f"C{n}"
    return Symmetries(discrete=discrete, continuous=continuous, summary=summary)


def load_declared(path: str | Path) -> Symmetries:
    """A JSON file with BOP `symmetries_discrete` (4x4 row-major, mm, model frame after centring)
    and/or `symmetries_continuous` ({axis, offset})."""
    path = Path(path)
    if not path.is_file():
        raise BinsightError("symmetry file not found", file=path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise BinsightError(f"not valid JSON: {e}", file=path) from None
    if not isinstance(data, dict):
        raise BinsightError("expected an object with symmetries_discrete/symmetries_continuous", file=path)
    unknown = set(data) - {"symmetries_discrete", "symmetries_continuous"}
    if unknown:
        raise BinsightError(
            f"unknown keys {sorted(unknown)} (allowed: symmetries_discrete, symmetries_continuous)", file=path
        )
    sym = Symmetries()
    for i, m in enumerate(data.get("symmetries_discrete", [])):
        fld = f"symmetries_discrete[{i}]"
        arr = np.asarray(m, dtype=np.float64) if isinstance(m, list) else None
        if arr is None or arr.size != 16 or not np.all(np.isfinite(arr)):
            raise BinsightError("expected 16 finite numbers (row-major 4x4)", file=path, field=fld)
        T = arr.reshape(4, 4)
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
            raise BinsightError("rotation part is not a proper rotation", file=path, field=fld)
        if np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
            raise BinsightError("last row must be 0 0 0 1", file=path, field=fld)
        sym.discrete.append(T)
    for i, s in enumerate(data.get("symmetries_continuous", [])):
        fld = f"symmetries_continuous[{i}]"
        if not isinstance(s, dict) or set(s) != {"axis", "offset"}:
            raise BinsightError("expected {axis: [3], offset: [3]}", file=path, field=fld)
        ax = np.asarray(s["axis"], dtype=np.float64)
        off = np.asarray(s["offset"], dtype=np.float64)
        if ax.shape != (3,) or off.shape != (3,) or np.linalg.norm(ax) < 1e-9:
            raise BinsightError("axis and offset must be 3 numbers, axis non-zero", file=path, field=fld)
        sym.continuous.append({"axis": [float(x) for x in ax / np.linalg.norm(ax)], "offset": off.tolist()})
    n = len(sym.discrete) + len(sym.continuous)
    sym.summary = f"declared: {len(sym.discrete)} discrete, {len(sym.continuous)} continuous" if n else "none"
    return sym
