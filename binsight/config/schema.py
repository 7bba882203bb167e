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
from binsight.config.validate import RecipeConfig, ValidateConfig
from binsight.io.errors import BinsightError


class CadConfig(Section):
    """CAD intake (`binsight cad`)."""

    units: Literal["auto", "mm", "m", "inch"] = Field(
        "auto", description="Units of the CAD file; auto infers them from the part's size (plausible_size_mm)."
    )
    plausible_size_mm: tuple[float, float] = Field(
        (10.0, 600.0), description="[low, high] largest side of a part, in mm, that `units: auto` accepts as plausible."
    )
    max_faces: int = Field(
        2_000_000, ge=4, le=50_000_000, description="Most faces a CAD mesh may have; more is an error."
    )
    n_keypoints: int = Field(
        10,
        ge=3,
        le=64,
        description="Surface keypoints by farthest point sampling; the part's centre is added as one more.",
    )
    surface_samples: int = Field(
        20_000, ge=1_000, le=1_000_000, description="Surface samples that keypoints and symmetry detection draw from."
    )
    symmetry: str = Field(
        "auto", description="auto = detect, none = no symmetry, or the path to a BOP-style symmetry JSON file."
    )
    symmetry_tolerance: float = Field(
        0.01, gt=0.0, le=0.1, description="Tolerance of symmetry detection, as a fraction of the part's diameter."
    )
    max_symmetry_order: int = Field(
        64,
        ge=2,
        le=128,
        description="Highest rotational order tested; a part that passes it counts as continuously symmetric.",
    )
    seed: int = Field(0, ge=0, description="Seed of the surface sampling (keypoints and symmetry detection).")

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

    width: int = Field(640, ge=16, le=8192, description="Image width in px.")
    height: int = Field(512, ge=16, le=8192, description="Image height in px.")
    fx: float = Field(1083.0, gt=0, description="Focal length along x, in px.")
    fy: float = Field(1083.0, gt=0, description="Focal length along y, in px.")
    cx: float | None = Field(None, description="Principal point x in px; None = the image centre, (width - 1) / 2.")
    cy: float | None = Field(None, description="Principal point y in px; None = the image centre, (height - 1) / 2.")
    depth_scale: float = Field(0.1, gt=0, le=10.0, description="mm per unit of the uint16 depth PNGs.")


class ViewPlanConfig(Section):
    """Eye-in-hand views on a spherical cap above the bin centre."""

    views: int = Field(8, ge=1, le=128, description="Camera views per scene.")
    polar_deg: Range = Field(
        (0.0, 30.0), description="[low, high] angle of the view from the vertical, in degrees (uniform on the cap)."
    )
    distance_mm: Range | Literal["auto"] = Field(
        "auto",
        description="[low, high] camera distance from its look-at point, in mm; auto = from the part's size "
        "(generate.sizing).",
    )
    lookat_jitter_mm: float = Field(
        20.0, ge=0, le=500, description="Random offset of the look-at point, in mm (half of it vertically)."
    )
    roll_deg: Range = Field((-180.0, 180.0), description="[low, high] camera roll about its optical axis, in degrees.")
    poses_file: str | None = Field(
        None, description='JSON list of {"R_w2c": [9], "t_w2c": [3]} that replaces the plan; None = the plan.'
    )

    @model_validator(mode="after")
    def _ranges(self) -> ViewPlanConfig:
        _ordered("polar_deg", self.polar_deg)
        _ordered("roll_deg", self.roll_deg)
        if self.polar_deg[0] < 0 or self.polar_deg[1] > 89:
            raise ValueError("polar_deg must lie in [0, 89]")
        if self.distance_mm == "auto":
            return self
        _ordered("distance_mm", self.distance_mm)
        if self.distance_mm[0] < 100:
            raise ValueError("distance_mm must be at least 100")
        return self


class BinConfig(Section):
    """The bin the parts are dropped into."""

    inner_mm: tuple[float, float, float] | Literal["auto"] = Field(
        "auto", description="Inner length, width and depth of the bin, in mm; auto = from the part's size."
    )
    jitter_mm: float = Field(
        20.0, ge=0, le=200, description="Random change of each inner dimension per scene, +- this many mm."
    )
    wall_mm: float = Field(
        50.0, ge=30, le=500, description="Wall thickness in mm; thin walls let parts tunnel through in Bullet."
    )
    floor_mm: float = Field(
        50.0, ge=30, le=500, description="Floor thickness in mm; thin floors let parts tunnel through in Bullet."
    )


class PartsConfig(Section):
    """The parts dropped into each bin."""

    count: tuple[int, int] | Literal["auto"] = Field(
        "auto", description="[low, high] number of target parts (obj_id 1) per scene; auto = from the part's size."
    )
    distractors: list[str] = Field(
        [], description="CAD files or embedded part names of distractors, annotated with obj_id 2, 3, ..."
    )
    distractor_count: tuple[int, int] = Field((0, 0), description="[low, high] number of distractor parts per scene.")
    drop_height_mm: float = Field(
        60.0, ge=0, le=2000, description="Drop height of the lowest part above the bin's rim, in mm."
    )

    @model_validator(mode="after")
    def _ranges(self) -> PartsConfig:
        _ordered("distractor_count", self.distractor_count)
        if self.count == "auto":
            return self
        _ordered("count", self.count)
        if self.count[0] < 1:
            raise ValueError("count must be at least 1")
        return self


class SizingConfig(Section):
    """How a scene follows the part's size where bin, part count or camera distance are auto: the camera
    stands where the part spans `part_width` of the image (within the sensor's range), the bin fills the
    view there and the parts cover its floor."""

    part_width: float = Field(
        0.23, gt=0.01, le=1.0, description="The part's diameter over the image width at the camera's middle distance."
    )
    bin_fill: float = Field(
        0.72, gt=0.1, le=1.0, description="Bin inner length over the width the view covers at the middle distance."
    )
    parts_per_area: float = Field(
        2.4, gt=0, le=50, description="Target parts per diameter squared of bin floor (the pile's density)."
    )
    max_parts: int = Field(60, ge=1, le=1000, description="Most target parts per scene (render and physics time).")


class PhysicsConfig(Section):
    """The drop into the bin (Blender's rigid bodies, Bullet)."""

    shape: Literal["CONVEX_HULL", "MESH"] = Field("CONVEX_HULL", description="Collision shape of the parts.")
    world_scale: float = Field(
        1.0, ge=1.0, le=100.0, description="Scale of the physics world; x10 makes MESH shapes robust at real scale."
    )
    fps: int = Field(60, ge=10, le=1000, description="Simulation frames per second.")
    substeps: int = Field(10, ge=1, le=100, description="Physics substeps per frame.")
    solver_iterations: int = Field(20, ge=1, le=200, description="Constraint solver iterations per step.")
    max_seconds: float = Field(
        8.0, gt=0, le=60, description="Simulated time limit in s; reaching it unsettled is accepted."
    )
    speed_threshold_mm_s: float = Field(5.0, gt=0, description="Parts slower than this, in mm/s, count as at rest.")
    calm_seconds: float = Field(
        0.3, ge=0, le=10, description="Time in s that every part must stay at rest for the drop to count as settled."
    )
    margin_mm: float = Field(0.2, ge=0, le=5, description="Collision margin in mm.")
    friction: float = Field(0.5, ge=0, le=2, description="Friction coefficient of parts and bin.")
    restitution: float = Field(0.1, ge=0, le=1, description="Bounciness of parts and bin (0 = none).")
    min_parts_kept: int = Field(
        1, ge=0, description="Fewest target parts that must end in the bin; fewer and the drop is redone."
    )
    max_interpenetration_mm: float = Field(
        0.5, gt=0, description="Most overlap of two parts, measured on the meshes, in mm; above it the drop is redone."
    )


class MaterialConfig(Section):
    """Materials of the parts, the bin and the ground, drawn per scene."""

    metallic: Range = Field((0.6, 1.0), description="[low, high] metallic value of the parts.")
    roughness: Range = Field((0.05, 0.5), description="[low, high] roughness of the parts.")
    palettes: list[Literal["steel", "brass", "aluminium", "dark_steel", "copper"]] = Field(
        ["steel", "brass", "aluminium"],
        description="Finishes drawn from; one batch of parts per scene shares a finish.",
    )
    colour_jitter: float = Field(
        0.05, ge=0, le=0.5, description="Random change of each colour channel of the finish, +- this much."
    )
    wear: Range = Field(
        (0.0, 0.15), description="[low, high] roughness variation by procedural noise (scratches and wear)."
    )
    bump: Range = Field((0.0, 0.1), description="[low, high] strength of the wear noise's faint bump.")
    bin_roughness: Range = Field((0.3, 0.9), description="[low, high] roughness of the bin.")
    ground_roughness: Range = Field((0.3, 1.0), description="[low, high] roughness of the ground.")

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
    """The scene's lights, drawn per scene."""

    count: tuple[int, int] = Field((1, 4), description="[low, high] number of lights.")
    types: list[Literal["POINT", "AREA", "SPOT"]] = Field(
        ["POINT", "AREA", "SPOT"], description="Light types drawn from."
    )
    irradiance_w_m2: Range = Field(
        (1.0, 6.0),
        description="[low, high] total irradiance at the bin centre in W/m^2, split at random among the lights.",
    )
    temperature_k: Range = Field((3500.0, 7500.0), description="[low, high] colour temperature of each light, in K.")
    distance_mm: Range = Field(
        (700.0, 1500.0), description="[low, high] distance of each light from the bin centre, in mm."
    )
    polar_deg: Range = Field((0.0, 60.0), description="[low, high] angle of each light from the vertical, in degrees.")
    world_strength: Range = Field((0.05, 0.4), description="[low, high] strength of the ambient world light.")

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
    """The RGB render (Blender Cycles)."""

    samples: int = Field(8, ge=1, le=4096, description="Path-tracing samples per pixel.")
    denoise: bool = Field(True, description="Denoise the RGB render.")
    max_bounces: int = Field(3, ge=0, le=32, description="Most light bounces of a path (the glossy ones on the metal).")
    diffuse_bounces: int = Field(
        1,
        ge=0,
        le=32,
        description="Most diffuse bounces; a second barely changes the diffuse bin, ground and parts, at a cost.",
    )
    caustics: bool = Field(
        False,
        description="Reflective caustics (light the metal casts on bin and parts); off as usual in production: costly.",
    )
    threads: int = Field(2, ge=1, le=256, description="CPU threads per Blender render.")


class SensorNoiseConfig(Section):
    """Applied to the rendered RGB after Blender."""

    noise_std: Range = Field((0.0, 3.0), description="[low, high] std of the per-view pixel noise, in 8-bit levels.")
    blur_sigma_px: Range = Field((0.0, 0.7), description="[low, high] Gaussian blur sigma of each view, in px.")
    exposure: Range = Field((0.85, 1.15), description="[low, high] brightness gain of each view.")


class ProjectorConfig(Section):
    """The dot projector: the pattern is fixed per sensor (its own seed), like a real device."""

    power_w: float = Field(60.0, gt=0, le=10_000, description="Power of the projector light, in W (Blender).")
    density: float = Field(0.3, gt=0, le=0.9, description="Fraction of the pattern covered by dots.")
    dot_radius_px: float = Field(0.8, gt=0.3, le=10, description="Dot radius in pattern pixels.")
    pattern_scale: float = Field(
        1.0, gt=0.1, le=8, description="Pattern pixels per camera pixel; about one keeps dots near pixel size."
    )
    seed: int = Field(1234, ge=0, description="Seed of the dot pattern.")


class SgbmConfig(Section):
    """OpenCV StereoSGBM; P1 = p1_factor * block^2 and P2 = p2_factor * block^2 (single channel)."""

    mode: Literal["SGBM", "HH", "3WAY", "HH4"] = Field("3WAY", description="StereoSGBM mode.")
    block_size: int = Field(
        9,
        ge=1,
        le=31,
        description="Odd matching block size in px; 9: more valid depth on metal than 5, sharper than 11.",
    )
    p1_factor: float = Field(
        8.0, ge=0, description="P1 / block_size^2: the penalty of a 1 px disparity change between neighbours."
    )
    p2_factor: float = Field(
        32.0, ge=0, description="P2 / block_size^2: the penalty of larger disparity changes; must exceed p1_factor."
    )
    disp12_max_diff: int = Field(1, ge=-1, le=64, description="Left-right consistency check tolerance in px; -1 = off.")
    uniqueness_ratio: int = Field(
        10, ge=0, le=100, description="Margin in percent by which the best match must beat the second best."
    )
    speckle_window_size: int = Field(
        100,
        ge=0,
        le=10_000,
        description="Largest region in px that the speckle filter may invalidate as noise; 0 = off.",
    )
    speckle_range: int = Field(
        2, ge=0, le=64, description="Largest disparity variation within a connected component (OpenCV speckleRange)."
    )
    pre_filter_cap: int = Field(
        31,
        ge=1,
        le=63,
        description="Clip of the x-derivative pre-filter; 31 rather than 63: robust to the IR render noise.",
    )

    @model_validator(mode="after")
    def _odd(self) -> SgbmConfig:
        if self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd, got {self.block_size}")
        if self.p2_factor <= self.p1_factor:
            raise ValueError("p2_factor must be greater than p1_factor (OpenCV requires P2 > P1)")
        return self


class DepthNoiseConfig(Section):
    """Extra noise on the stereo depth."""

    quantization_mm: float = Field(
        0.0, ge=0, le=50, description="The sensor's depth step in mm; 0 = SGBM's 1/16 px only."
    )
    flying_pixel_prob: float = Field(
        0.0, ge=0, le=1, description="Chance that a pixel at a depth edge mixes the two surfaces."
    )
    disparity_noise_px: float = Field(
        0.0, ge=0, le=5, description="Std of Gaussian noise added to the disparity, in px; 0 = none."
    )


class StereoConfig(Section):
    """Simulated active stereo: depth/ holds the stereo depth (registered to RGB, the left camera)."""

    enabled: bool = Field(True, description="Simulate the stereo depth; off = depth/ holds the renderer's exact depth.")
    baseline_mm: float = Field(101.0, gt=1, le=2000, description="Stereo baseline in mm (Ensenso N35-like).")
    projector_offset_mm: float | None = Field(
        None, description="Projector position along +x from the left camera, in mm; None = baseline / 2."
    )
    depth_range_mm: Range = Field(
        (450.0, 1100.0), description="[near, far] depth in mm; sets the SGBM disparity search range."
    )
    samples: int = Field(
        3,
        ge=1,
        le=4096,
        description="Samples per pixel of the IR renders; few suffice undenoised with sgbm.pre_filter_cap 31.",
    )
    denoise: bool = Field(
        False, description="Denoise the IR renders (OIDN); off: the denoised pair gives denser but less accurate depth."
    )
    shared_left_render: bool = Field(
        True, description="Take the left IR image from the RGB render (light groups): one render fewer per view."
    )
    ambient: float = Field(0.02, ge=0, le=10, description="World light strength in the IR pass.")
    keep_ir: bool = Field(False, description="Also store the IR images in ir_left/ and ir_right/.")
    projector: ProjectorConfig = Field(ProjectorConfig(), description="The dot projector.")
    sgbm: SgbmConfig = Field(SgbmConfig(), description="Stereo matching.")
    noise: DepthNoiseConfig = Field(DepthNoiseConfig(), description="Extra noise on the stereo depth.")

    @model_validator(mode="after")
    def _range(self) -> StereoConfig:
        _ordered("depth_range_mm", self.depth_range_mm)
        if self.depth_range_mm[0] <= 0:
            raise ValueError("depth_range_mm must be positive")
        return self


class GenerateConfig(Section):
    """Scene generation (`binsight generate`)."""

    part: str = Field("bracket", description="CAD file or embedded part name of the target part (obj_id 1).")
    scenes: int = Field(10, ge=1, le=100_000, description="Scenes to generate.")
    seed: int = Field(0, ge=0, description="Seed of the scene plans (with the split and scene id).")
    workers: int = Field(1, ge=1, le=64, description="Scenes generated in parallel.")
    retries: int = Field(3, ge=0, le=20, description="New attempts at a scene whose drop failed.")
    rgb_format: Literal["auto", "png", "jpg"] = Field(
        "auto", description="RGB files: auto = JPEG for train_pbr and PNG for test, as the BOP datasets ship them."
    )
    jpeg_quality: int = Field(95, ge=50, le=100, description="JPEG quality of the RGB files written as JPEG.")
    camera: CameraConfig = Field(CameraConfig(), description="Camera intrinsics.")
    view_plan: ViewPlanConfig = Field(ViewPlanConfig(), description="Camera views per scene.")
    bin: BinConfig = Field(BinConfig(), description="The bin.")
    parts: PartsConfig = Field(PartsConfig(), description="The parts dropped into the bin.")
    sizing: SizingConfig = Field(
        SizingConfig(), description="Bin, part count and camera distance from the part's size."
    )
    physics: PhysicsConfig = Field(PhysicsConfig(), description="The drop simulation.")
    material: MaterialConfig = Field(MaterialConfig(), description="Materials.")
    lights: LightConfig = Field(LightConfig(), description="Lights.")
    render: RenderConfig = Field(RenderConfig(), description="The RGB render.")
    sensor_noise: SensorNoiseConfig = Field(SensorNoiseConfig(), description="Noise on the rendered RGB.")
    stereo: StereoConfig = Field(StereoConfig(), description="Simulated active stereo depth.")


class Config(Section):
    """The whole run config: one section per stage."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, populate_by_name=True)

    cad: CadConfig = Field(CadConfig(), description="CAD intake.")
    generate: GenerateConfig = Field(GenerateConfig(), description="Scene generation.")
    train: TrainConfig = Field(TrainConfig(), description="Training.")
    # `validate` would shadow pydantic's BaseModel.validate: the YAML key is an alias.
    validation: ValidateConfig = Field(ValidateConfig(), alias="validate", description="Validation.")
    recipe: RecipeConfig = Field(RecipeConfig(), description="The end-to-end recipe of `fit` and `demo`.")

    @model_validator(mode="before")
    @classmethod
    def _former_names(cls, data: Any) -> Any:
        """Configs stored in runs from before `demo` was renamed `recipe` still load."""
        if isinstance(data, dict) and "demo" in data and "recipe" not in data:
            data = {**data, "recipe": data["demo"]}
            del data["demo"]
        return data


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
            loaded = yaml.safe_load(p.read_text(encoding="utf-8"))
        except UnicodeDecodeError as e:
            raise BinsightError(f"not UTF-8 text: byte at offset {e.start}", file=p) from None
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
