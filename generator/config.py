"""YAML presets validated by a pydantic schema, with `--set dotted.key=value` overrides.

Every unknown key or out-of-range value is an error naming the key, the value and what is allowed.
Stages add their own section to `Config`; each section forbids unknown keys.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, Field, ValidationError, model_validator

from generator.config_base import Section
from generator.errors import BinsightError
from trainer.config_schema import TrainConfig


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


class Config(Section):
    cad: CadConfig = CadConfig()
    train: TrainConfig = TrainConfig()


def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str] | None:
    """The field names of the section at `loc` (for 'unknown key' errors)."""
    cur: Any = model
    for part in loc[:-1]:
        fields = getattr(cur, "model_fields", None)
        if not fields or part not in fields:
            return None
        cur = fields[part].annotation
    fields = getattr(cur, "model_fields", None)
    return sorted(fields) if fields else None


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
    return cfg.model_dump(mode="json")
