"""Scene plans: everything random about a scene, drawn from (seed, scene index, attempt) only.

A plan is plain data (JSON-serialisable); the simulator and the renderer just carry it out
(Kubric's split of scene description and simulator). World frame: bin interior floor centre at the
origin, z up, mm.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from binsight.config.schema import GenerateConfig, LightConfig, ViewPlanConfig
from binsight.io.errors import BinsightError
from binsight.scene.sizing import sized

PALETTES = {
    "steel": (0.62, 0.63, 0.65),
    "dark_steel": (0.35, 0.36, 0.38),
    "aluminium": (0.85, 0.86, 0.88),
    "brass": (0.78, 0.62, 0.32),
    "copper": (0.80, 0.45, 0.33),
}


@dataclass
class PartPlan:
    inst: int
    obj_id: int
    target: bool
    location_mm: list[float]
    quat_wxyz: list[float]
    material: dict


@dataclass
class CameraPlan:
    R_w2c: list[float]  # row-major 3x3, OpenCV camera frame
    t_w2c: list[float]  # mm


@dataclass
class ScenePlan:
    scene_id: int
    attempt: int
    seed: list[int]
    bin: dict
    ground: dict
    parts: list[PartPlan]
    cameras: list[CameraPlan]
    lights: list[dict]
    world: dict
    noise: dict
    render_seed: int

    def to_dict(self) -> dict:
        return asdict(self)


def _u(rng: np.random.Generator, r) -> float:
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def random_quaternion(rng: np.random.Generator) -> list[float]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return [float(x) for x in q]


def kelvin_to_rgb(kelvin: float) -> list[float]:
    """Approximate black-body colour (Tanner Helland's fit), normalised to max 1."""
    t = kelvin / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * np.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * np.log(t - 10) - 305.0447927307)
    c = np.clip([r, g, b], 0, 255) / 255.0
    return [float(x) for x in c / c.max()]


def look_at(centre: np.ndarray, target: np.ndarray, roll: float) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (OpenCV: x right, y down, z forward) for a camera at `centre` looking at `target`."""
    f = target - centre
    f /= np.linalg.norm(f)
    a = np.array([0.0, 1.0, 0.0]) if abs(f[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(f, a)
    x /= np.linalg.norm(x)
    y = np.cross(f, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    R = np.stack([x, y, f])
    return R, -R @ centre


def _material(rng: np.random.Generator, cfg: GenerateConfig, base: tuple[float, float, float]) -> dict:
    m = cfg.material
    jitter = rng.uniform(-m.colour_jitter, m.colour_jitter, size=3)
    return {
        "color": [float(np.clip(c + j, 0.0, 1.0)) for c, j in zip(base, jitter, strict=True)],
        "metallic": _u(rng, m.metallic),
        "roughness": _u(rng, m.roughness),
        "wear": _u(rng, m.wear),
        "bump": _u(rng, m.bump),
        "wear_scale": float(rng.uniform(150, 600)),
        "wear_seed": float(rng.uniform(0, 100)),
    }


def load_view_file(path: str) -> list[CameraPlan]:
    p = Path(path)
    if not p.is_file():
        raise BinsightError("camera pose file not found", file=p, field="generate.view_plan.poses_file")
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise BinsightError(f"not valid JSON: {e}", file=p) from None
    if not isinstance(data, list) or not data:
        raise BinsightError("expected a non-empty list of {R_w2c, t_w2c}", file=p)
    cams = []
    for i, c in enumerate(data):
        try:
            R = np.asarray(c["R_w2c"], float).reshape(3, 3)
            t = np.asarray(c["t_w2c"], float).reshape(3)
        except (KeyError, ValueError, TypeError):
            raise BinsightError("expected R_w2c (9 numbers) and t_w2c (3 numbers)", file=p, field=f"[{i}]") from None
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise BinsightError("R_w2c is not a rotation", file=p, field=f"[{i}].R_w2c")
        cams.append(CameraPlan(R.reshape(-1).tolist(), t.tolist()))
    return cams


def plan_scene(
    cfg: GenerateConfig,
    scene_id: int,
    attempt: int,
    diameters: dict[int, float],
    fixed_views: list[CameraPlan] | None,
    split_index: int = 0,
) -> ScenePlan:
    """Everything random about one scene, drawn from one generator in a fixed order (bin, ground, parts,
    views, lights, world, noise): the same seed gives the same scene."""
    cfg = sized(cfg, diameters[1])
    # The split is part of the seed: a test split never repeats the training scenes.
    seed = [cfg.seed, split_index, scene_id, attempt]
    rng = np.random.default_rng(seed)
    bin_spec = _plan_bin(rng, cfg)
    inner = bin_spec["inner_mm"]
    ground = {
        "material": {
            "color": [float(x) for x in np.clip(rng.uniform(0.05, 0.5) + rng.uniform(-0.08, 0.08, 3), 0, 1)],
            "metallic": 0.0,
            "roughness": _u(rng, cfg.material.ground_roughness),
        }
    }
    parts = _plan_parts(rng, cfg, inner, diameters)
    cameras = fixed_views if fixed_views is not None else _plan_views(rng, cfg.view_plan, inner)
    lights = _plan_lights(rng, cfg.lights)
    world = {"color": [float(x) for x in rng.uniform(0.4, 1.0, size=3)], "strength": _u(rng, cfg.lights.world_strength)}
    sn = cfg.sensor_noise
    noise = {
        "noise_std": [_u(rng, sn.noise_std) for _ in cameras],
        "blur_sigma_px": [_u(rng, sn.blur_sigma_px) for _ in cameras],
        "exposure": [_u(rng, sn.exposure) for _ in cameras],
        "seed": int(rng.integers(2**31)),
    }
    return ScenePlan(
        scene_id=scene_id,
        attempt=attempt,
        seed=seed,
        bin=bin_spec,
        ground=ground,
        parts=parts,
        cameras=cameras,
        lights=lights,
        world=world,
        noise=noise,
        render_seed=int(rng.integers(2**31)),
    )


def _plan_bin(rng: np.random.Generator, cfg: GenerateConfig) -> dict:
    b = cfg.bin
    inner = [float(x + rng.uniform(-b.jitter_mm, b.jitter_mm)) for x in b.inner_mm]
    inner[2] = max(inner[2], 30.0)
    return {
        "inner_mm": inner,
        "wall_mm": b.wall_mm,
        "floor_mm": b.floor_mm,
        "material": {
            # Industrial bins: greys with a slight tint.
            "color": [float(x) for x in np.clip(rng.uniform(0.08, 0.45) + rng.uniform(-0.06, 0.06, 3), 0, 1)],
            "metallic": float(rng.uniform(0.0, 0.3)),
            "roughness": _u(rng, cfg.material.bin_roughness),
        },
    }


def _plan_parts(rng: np.random.Generator, cfg: GenerateConfig, inner: list[float],
                diameters: dict[int, float]) -> list[PartPlan]:
    """The parts and distractors, stacked above the bin in a random order so none overlap at the start."""
    n_target = int(rng.integers(cfg.parts.count[0], cfg.parts.count[1] + 1))
    n_distr = int(rng.integers(cfg.parts.distractor_count[0], cfg.parts.distractor_count[1] + 1))
    distractor_ids = list(range(2, 2 + len(cfg.parts.distractors)))
    kinds = [1] * n_target + ([int(rng.choice(distractor_ids)) for _ in range(n_distr)] if distractor_ids else [])
    order = rng.permutation(len(kinds))
    palette = [PALETTES[p] for p in cfg.material.palettes]
    base_colour = palette[int(rng.integers(len(palette)))]  # one batch of parts shares a finish
    parts = []
    z = inner[2] + cfg.parts.drop_height_mm
    for inst, k in enumerate(order):
        obj_id = kinds[k]
        d = diameters[obj_id]
        margin = d / 2
        x = rng.uniform(-inner[0] / 2 + margin, inner[0] / 2 - margin) if inner[0] > 2 * margin else 0.0
        y = rng.uniform(-inner[1] / 2 + margin, inner[1] / 2 - margin) if inner[1] > 2 * margin else 0.0
        z += d / 2
        parts.append(
            PartPlan(
                inst=inst,
                obj_id=obj_id,
                target=obj_id == 1,
                location_mm=[float(x), float(y), float(z)],
                quat_wxyz=random_quaternion(rng),
                material=_material(rng, cfg, base_colour),
            )
        )
        z += d / 2 + 2.0
    return parts


def _plan_views(rng: np.random.Generator, vp: ViewPlanConfig, inner: list[float]) -> list[CameraPlan]:
    """Eye-in-hand views on the spherical cap above the bin, looking near its centre."""
    cameras = []
    target0 = np.array([0.0, 0.0, inner[2] * 0.3])
    for _ in range(vp.views):
        cos_lo, cos_hi = np.cos(np.radians(vp.polar_deg[1])), np.cos(np.radians(vp.polar_deg[0]))
        theta = np.arccos(rng.uniform(cos_lo, cos_hi))  # uniform on the cap
        phi = rng.uniform(0, 2 * np.pi)
        dist = _u(rng, vp.distance_mm)
        target = target0 + rng.uniform(-vp.lookat_jitter_mm, vp.lookat_jitter_mm, size=3) * [1, 1, 0.5]
        centre = target + dist * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
        R, t = look_at(centre, target, np.radians(_u(rng, vp.roll_deg)))
        cameras.append(CameraPlan(R.reshape(-1).tolist(), t.tolist()))
    return cameras


def _plan_lights(rng: np.random.Generator, lc: LightConfig) -> list[dict]:
    """The lights, their total irradiance at the bin split among them at random."""
    n_lights = int(rng.integers(lc.count[0], lc.count[1] + 1))
    shares = rng.dirichlet(np.ones(n_lights)) * _u(rng, lc.irradiance_w_m2)  # W/m^2 per light at the bin
    lights = []
    for e_i in shares:
        theta = np.radians(_u(rng, lc.polar_deg))
        phi = rng.uniform(0, 2 * np.pi)
        dist = _u(rng, lc.distance_mm)
        kind = str(rng.choice(lc.types))
        # Blender: a point or spot light of power P has intensity P/(4 pi) W/sr; an area light aimed at
        # the bin, P/pi on its axis (its size is small against the distance).
        solid = np.pi if kind == "AREA" else 4 * np.pi
        lights.append(
            {
                "type": kind,
                "location_mm": [float(dist * np.sin(theta) * np.cos(phi)), float(dist * np.sin(theta) * np.sin(phi)),
                                float(dist * np.cos(theta))],
                "power_w": float(e_i * solid * (dist / 1000.0) ** 2),
                "color": kelvin_to_rgb(_u(rng, lc.temperature_k)),
                "size_mm": float(rng.uniform(50, 400)),
                "spot_deg": float(rng.uniform(40, 90)),
            }
        )
    return lights
