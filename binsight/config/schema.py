"""YAML presets validated by a pydantic schema, with `--set dotted.key=value` overrides.

Every unknown key or out-of-range value is an error naming the key, the value and what is allowed.
Stages add their own section to `Config`; each section forbids unknown keys.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from binsight.config.base import Section
from binsight.config.train import TrainConfig
from binsight.config.validate import DemoConfig, ValidateConfig
from binsight.io.errors import BinsightError


class CadConfig(Section):
    """CAD intake (`binsight cad`)."""

    units: Literal["auto", "mm", "m", "inch"] = "auto"
    # Largest side of a bin-picking part, in mm, that `units: auto` accepts as plausible.
    plausible_size_mm: tuple[float, float] = (10.0, 600.0)
    max_faces: int = Field(2_000_000, ge=4, le=50_000_000)
    n_keypoints: int = Field(10, ge=3, le=64)
    surface_samples: int = Field(20_000, ge=1_000, le=1_000_000)
    symmetry: str = "auto"  # auto | none | path to a BOP-style symmetry JSON file
    # Tolerance of symmetry detection, relative to the diameter.
    symmetry_tolerance: float = Field(0.01, gt=0.0, le=0.1)
    max_symmetry_order: int = Field(64, ge=2, le=128)
    seed: int = Field(0, ge=0)

    @model_validator(mode="after")
    def _size_range(self) -> CadConfig:
        lo, hi = self.plausible_size_mm
        if not 0 < lo < hi:
            raise ValueError(f"plausible_size_mm must be 0 < low < high, got {lo}, {hi}")
        return self


Range = tuple[float, float]


def _ordered(name: str, r: tuple) -> None:
    if r[0] > r[1]:
        raise ValueError(f"{name} must be [low, high] with low <= high, got {list(r)}")


class CameraConfig(Section):
    """Intrinsics; the default is an Ensenso-N35-like camera cropped to 640x512."""

    width: int = Field(640, ge=16, le=8192)
    height: int = Field(512, ge=16, le=8192)
    fx: float = Field(1083.0, gt=0)
    fy: float = Field(1083.0, gt=0)
    cx: float | None = None  # None: the image centre, (width - 1) / 2
    cy: float | None = None
    depth_scale: float = Field(0.1, gt=0, le=10.0)  # mm per unit of the uint16 depth PNGs


class ViewPlanConfig(Section):
    """Eye-in-hand views on a spherical cap above the bin centre."""

    views: int = Field(8, ge=1, le=128)
    polar_deg: Range = (0.0, 30.0)
    distance_mm: Range = (600.0, 800.0)
    lookat_jitter_mm: float = Field(20.0, ge=0, le=500)
    roll_deg: Range = (-180.0, 180.0)
    poses_file: str | None = None  # JSON list of {"R_w2c": [9], "t_w2c": [3]} replaces the plan

    @model_validator(mode="after")
    def _ranges(self) -> ViewPlanConfig:
        _ordered("polar_deg", self.polar_deg)
        _ordered("distance_mm", self.distance_mm)
        _ordered("roll_deg", self.roll_deg)
        if self.polar_deg[0] < 0 or self.polar_deg[1] > 89:
            raise ValueError("polar_deg must lie in [0, 89]")
        if self.distance_mm[0] < 100:
            raise ValueError("distance_mm must be at least 100")
        return self


class BinConfig(Section):
    inner_mm: tuple[float, float, float] = (300.0, 200.0, 100.0)
    jitter_mm: float = Field(20.0, ge=0, le=200)
    # Thin walls let parts tunnel through in Bullet; 50 mm was measured to hold.
    wall_mm: float = Field(50.0, ge=30, le=500)
    floor_mm: float = Field(50.0, ge=30, le=500)


class PartsConfig(Section):
    count: tuple[int, int] = (12, 20)
    distractors: list[str] = []  # CAD files or embedded part names, annotated with obj_id 2, 3, ...
    distractor_count: tuple[int, int] = (0, 0)
    drop_height_mm: float = Field(60.0, ge=0, le=2000)  # above the rim, for the lowest part

    @model_validator(mode="after")
    def _ranges(self) -> PartsConfig:
        _ordered("count", self.count)
        _ordered("distractor_count", self.distractor_count)
        if self.count[0] < 1:
            raise ValueError("count must be at least 1")
        return self


class PhysicsConfig(Section):
    shape: Literal["CONVEX_HULL", "MESH"] = "CONVEX_HULL"
    world_scale: float = Field(1.0, ge=1.0, le=100.0)  # x10 makes MESH shapes robust at real scale
    fps: int = Field(60, ge=10, le=1000)
    substeps: int = Field(10, ge=1, le=100)
    solver_iterations: int = Field(20, ge=1, le=200)
    max_seconds: float = Field(8.0, gt=0, le=60)
    speed_threshold_mm_s: float = Field(5.0, gt=0)
    calm_seconds: float = Field(0.3, ge=0, le=10)
    margin_mm: float = Field(0.2, ge=0, le=5)
    friction: float = Field(0.5, ge=0, le=2)
    restitution: float = Field(0.1, ge=0, le=1)
    min_parts_kept: int = Field(1, ge=0)
    max_interpenetration_mm: float = Field(0.5, gt=0)  # measured on the meshes; above it the drop is redone


class MaterialConfig(Section):
    metallic: Range = (0.6, 1.0)
    roughness: Range = (0.05, 0.5)
    palettes: list[Literal["steel", "brass", "aluminium", "dark_steel", "copper"]] = ["steel", "brass", "aluminium"]
    colour_jitter: float = Field(0.05, ge=0, le=0.5)
    wear: Range = (0.0, 0.15)  # roughness variation by procedural noise (scratches and wear)
    bump: Range = (0.0, 0.1)
    bin_roughness: Range = (0.3, 0.9)
    ground_roughness: Range = (0.3, 1.0)

    @model_validator(mode="after")
    def _ranges(self) -> MaterialConfig:
        for n in ("metallic", "roughness", "wear", "bump", "bin_roughness", "ground_roughness"):
            r = getattr(self, n)
            _ordered(n, r)
            if r[0] < 0 or r[1] > 1:
                raise ValueError(f"{n} must lie in [0, 1]")
        if not self.palettes:
            raise ValueError("palettes must not be empty")
        return self


class LightConfig(Section):
    count: tuple[int, int] = (1, 4)
    types: list[Literal["POINT", "AREA", "SPOT"]] = ["POINT", "AREA", "SPOT"]
    # Total irradiance of all lights at the bin centre, split among them at random; each light's power
    # follows from its type and distance (point/spot P = 4*pi*d^2*E, area P = pi*d^2*E on axis). Diffuse
    # grey (albedo 0.3) then renders at about 0.1-0.6 linear: bright and dim bins, rarely blown out.
    irradiance_w_m2: Range = (1.0, 6.0)
    temperature_k: Range = (3500.0, 7500.0)
    distance_mm: Range = (700.0, 1500.0)
    polar_deg: Range = (0.0, 60.0)
    world_strength: Range = (0.05, 0.4)

    @model_validator(mode="after")
    def _ranges(self) -> LightConfig:
        for n in ("count", "irradiance_w_m2", "temperature_k", "distance_mm", "polar_deg", "world_strength"):
            _ordered(n, getattr(self, n))
        if self.count[0] < 1:
            raise ValueError("count must be at least 1")
        if self.irradiance_w_m2[0] <= 0:
            raise ValueError("irradiance_w_m2 must be positive")
        if self.world_strength[0] <= 0:
            # The left IR image takes its weak ambient light from the world's share of the RGB render.
            raise ValueError("world_strength must be positive")
        return self


class RenderConfig(Section):
    samples: int = Field(8, ge=1, le=4096)
    denoise: bool = True
    max_bounces: int = Field(3, ge=0, le=32)
    # The bin, ground and rough parts are diffuse: a second diffuse bounce changed the RGB by 1.6 of
    # 255 levels on average and cost 0.2 CPU-s per view. Glossy paths (the metal) keep max_bounces.
    diffuse_bounces: int = Field(1, ge=0, le=32)
    # Reflective caustics (light the metal reflects onto the bin and onto other parts) are off, as
    # is usual in production: they cost 0.45 CPU-s per view (RGB + IR, default preset); without them
    # the RGB is 2% darker (mean absolute change, noise included: 4 of 255 levels on parts, 3 on
    # the rest; reflections of the lit bin in the metal stay) and the IR pair carries no pattern
    # dots reflected off the metal: valid part depth 71.6% vs 69.5%, within 2 mm 48.2% vs 45.9%
    # (3 views of one scene).
    caustics: bool = False
    threads: int = Field(2, ge=1, le=256)


class SensorNoiseConfig(Section):
    """Applied to the rendered RGB after Blender."""

    noise_std: Range = (0.0, 3.0)  # 8-bit levels
    blur_sigma_px: Range = (0.0, 0.7)
    exposure: Range = (0.85, 1.15)


class ProjectorConfig(Section):
    """The dot projector: the pattern is fixed per sensor (its own seed), like a real device."""

    power_w: float = Field(60.0, gt=0, le=10_000)
    density: float = Field(0.3, gt=0, le=0.9)  # fraction of the pattern covered by dots
    dot_radius_px: float = Field(0.8, gt=0.3, le=10)  # in pattern pixels
    # Pattern pixels per camera pixel (seen from the rig): about one keeps dots near pixel size.
    pattern_scale: float = Field(1.0, gt=0.1, le=8)
    seed: int = Field(1234, ge=0)


class SgbmConfig(Section):
    """OpenCV StereoSGBM; P1 = p1_factor * block^2 and P2 = p2_factor * block^2 (single channel)."""

    mode: Literal["SGBM", "HH", "3WAY", "HH4"] = "3WAY"
    # 9 rather than 5 (3 views of a default-preset scene, metal parts, left IR from the RGB render):
    # valid part pixels 73 -> 85%, median error 1.53 -> 1.29 mm (5 px blocks with the left IR rendered
    # on its own: 77%, 1.42 mm); 11 px gains little more (87%, 1.25 mm) and blurs edges further.
    block_size: int = Field(9, ge=1, le=31)
    p1_factor: float = Field(8.0, ge=0)
    p2_factor: float = Field(32.0, ge=0)
    disp12_max_diff: int = Field(1, ge=-1, le=64)  # the left-right consistency check (px); -1 = off
    uniqueness_ratio: int = Field(10, ge=0, le=100)
    speckle_window_size: int = Field(100, ge=0, le=10_000)
    speckle_range: int = Field(2, ge=0, le=64)
    # 31 rather than 63: clipping the x-derivative pre-filter harder makes SGBM robust to the render
    # noise of the undenoised IR pair (9 views of 3 default-preset scenes, metal parts: part pixels with
    # depth within 2 mm of the truth 39 -> 45%, more than 5 mm off 3.6 -> 6.6%). 15 gives 50% / 10%
    # there, but on polished metal (roughness 0.15, no wear) it fills the specular areas with the
    # depth of the pattern's mirror image: 47% of part pixels > 5 mm off, against 32% at 31.
    pre_filter_cap: int = Field(31, ge=1, le=63)

    @model_validator(mode="after")
    def _odd(self) -> SgbmConfig:
        if self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd, got {self.block_size}")
        if self.p2_factor <= self.p1_factor:
            raise ValueError("p2_factor must be greater than p1_factor (OpenCV requires P2 > P1)")
        return self


class DepthNoiseConfig(Section):
    quantization_mm: float = Field(0.0, ge=0, le=50)  # the sensor's depth step; 0 = SGBM's 1/16 px only
    flying_pixel_prob: float = Field(0.0, ge=0, le=1)  # at depth edges, mix the two surfaces
    disparity_noise_px: float = Field(0.0, ge=0, le=5)


class StereoConfig(Section):
    """Simulated active stereo: depth/ holds the stereo depth (registered to RGB, the left camera)."""

    enabled: bool = True
    baseline_mm: float = Field(101.0, gt=1, le=2000)  # Ensenso N35-like
    projector_offset_mm: float | None = None  # along +x from the left camera; None: baseline / 2
    depth_range_mm: Range = (450.0, 1100.0)  # sets the SGBM disparity search range
    # The right IR render: 3 spp, not denoised (session 5). OIDN made the depth denser but less
    # accurate; the raw pair with SGBM's pre-filter cap at 31 has as many part pixels within 2 mm of the
    # truth as the denoised pair at 4 spp and cap 63 had, and half as many > 5 mm off (9 views of 3
    # default-preset scenes, metal parts: 45% vs 45%, 6.6% vs 11.7%; valid 66% vs 74%, median error
    # 1.25 vs 1.54 mm), without the OIDN passes of both IR images (0.5 CPU-s each per view). But the
    # pipeline finds 1-3 fewer of the benchmark's 57 objects on it, with either network (README);
    # denoise: true, samples: 4, sgbm.pre_filter_cap: 63 bring the session-4 sensor back.
    samples: int = Field(3, ge=1, le=4096)
    denoise: bool = False
    # The left IR camera is the RGB camera: take the left IR image from the RGB render (light groups,
    # at render.samples) instead of a render of its own at `samples`. One render fewer per view (13.2 ->
    # 10.5 CPU-s at the default preset); the left image is a little noisier (the projector shares the
    # render's light samples with the RGB lights), which SGBM's 9 px blocks more than make up for.
    shared_left_render: bool = True
    ambient: float = Field(0.02, ge=0, le=10)  # world strength in the IR pass
    keep_ir: bool = False  # also store ir_left/ and ir_right/
    projector: ProjectorConfig = ProjectorConfig()
    sgbm: SgbmConfig = SgbmConfig()
    noise: DepthNoiseConfig = DepthNoiseConfig()

    @model_validator(mode="after")
    def _range(self) -> StereoConfig:
        _ordered("depth_range_mm", self.depth_range_mm)
        if self.depth_range_mm[0] <= 0:
            raise ValueError("depth_range_mm must be positive")
        return self


class GenerateConfig(Section):
    """Scene generation (`binsight generate`)."""

    part: str = "bracket"  # CAD file or embedded part name; obj_id 1
    scenes: int = Field(10, ge=1, le=100_000)
    seed: int = Field(0, ge=0)
    workers: int = Field(1, ge=1, le=64)
    retries: int = Field(3, ge=0, le=20)
    camera: CameraConfig = CameraConfig()
    view_plan: ViewPlanConfig = ViewPlanConfig()
    bin: BinConfig = BinConfig()
    parts: PartsConfig = PartsConfig()
    physics: PhysicsConfig = PhysicsConfig()
    material: MaterialConfig = MaterialConfig()
    lights: LightConfig = LightConfig()
    render: RenderConfig = RenderConfig()
    sensor_noise: SensorNoiseConfig = SensorNoiseConfig()
    stereo: StereoConfig = StereoConfig()


class Config(Section):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, populate_by_name=True)

    cad: CadConfig = CadConfig()
    generate: GenerateConfig = GenerateConfig()
    train: TrainConfig = TrainConfig()
    # `validate` would shadow pydantic's BaseModel.validate: the YAML key is an alias.
    validation: ValidateConfig = Field(ValidateConfig(), alias="validate")
    demo: DemoConfig = DemoConfig()


def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str] | None:
    """The field names of the section at `loc` (for 'unknown key' errors)."""
    cur: Any = model
    for part in loc[:-1]:
        fields = {(f.alias or n): f for n, f in (getattr(cur, "model_fields", None) or {}).items()}
        if part not in fields:
            return None
        cur = fields[part].annotation
    fields = getattr(cur, "model_fields", None)
    return sorted((f.alias or n) for n, f in fields.items()) if fields else None


def format_validation_error(err: ValidationError, source: str) -> BinsightError:
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        value = e.get("input")
        if e["type"] == "extra_forbidden":
            allowed = _allowed_keys(Config, tuple(e["loc"]))
            hint = f"; allowed keys: {', '.join(allowed)}" if allowed else ""
            lines.append(f"unknown key '{key}' (value {value!r}){hint}")
        else:
            msg = e["msg"].removeprefix("Value error, ")
            lines.append(f"'{key}' = {value!r}: {msg}")
    first = err.errors()[0]
    field = ".".join(str(p) for p in first["loc"]) or None
    return BinsightError("invalid config: " + "; ".join(lines), file=source, field=field)


def parse_set(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise BinsightError(f"--set expects dotted.key=value, got '{item}'", field=item)
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key or any(not p for p in key.split(".")):
        raise BinsightError(f"--set: bad key '{key}'", field=key)
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as e:
        raise BinsightError(f"--set {key}: cannot parse value '{raw}': {e}", field=key) from e
    return key.split("."), value


def _merge(base: dict[str, Any], path: list[str], value: Any) -> None:
    cur = base
    for p in path[:-1]:
        nxt = cur.get(p)
        if not isinstance(nxt, dict):
            nxt = {}
            cur[p] = nxt
        cur = nxt
    cur[path[-1]] = value


def load_config(path: str | Path | None = None, sets: list[str] | None = None) -> Config:
    """Defaults, then the YAML file, then each `--set` in order."""
    data: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        p = Path(path)
        source = str(p)
        if not p.is_file():
            raise BinsightError("config file not found", file=p)
        try:
            loaded = yaml.safe_load(p.read_text())
        except yaml.YAMLError as e:
            raise BinsightError(f"not valid YAML: {e}", file=p) from e
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise BinsightError("top level must be a mapping of sections", file=p)
        data = loaded
    for item in sets or []:
        keys, value = parse_set(item)
        _merge(data, keys, value)
        source = f"{source} (with --set)" if "--set" not in source else source
    try:
        return Config.model_validate(data)
    except ValidationError as e:
        raise format_validation_error(e, source) from None


def config_to_dict(cfg: Config) -> dict[str, Any]:
    return cfg.model_dump(mode="json", by_alias=True)
