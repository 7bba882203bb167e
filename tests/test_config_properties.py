"""Property tests (hypothesis) of the config parser and `--set`: any input ends in a Config or a
BinsightError naming the key, in-range values round-trip, out-of-range ones are refused by name."""

from __future__ import annotations

import math
from typing import Any, get_origin

import yaml
from annotated_types import Ge, Gt, Le, Lt
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from binsight.config.schema import Config, config_to_dict, load_config
from binsight.io.errors import BinsightError

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _numeric_fields(model: type[BaseModel], prefix: str = "") -> list[tuple[str, type, dict[str, float]]]:
    """(dotted key, int or float, bounds) of every plain numeric field of the schema."""
    out = []
    for name, f in model.model_fields.items():
        key = prefix + (f.alias or name)
        ann = f.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out += _numeric_fields(ann, key + ".")
        elif ann in (int, float) and get_origin(ann) is None:
            bounds = {}
            for m in f.metadata:
                for cls, k in ((Ge, "ge"), (Gt, "gt"), (Le, "le"), (Lt, "lt")):
                    if isinstance(m, cls):
                        bounds[k] = float(getattr(m, k))
            out.append((key, ann, bounds))
    return out


NUMERIC = _numeric_fields(Config)


def _get(cfg: Config, key: str) -> Any:
    cur: Any = config_to_dict(cfg)
    for p in key.split("."):
        cur = cur[p]
    return cur


def _in_range(kind: type, b: dict[str, float]) -> st.SearchStrategy:
    lo = b.get("ge", b.get("gt", -1e6))
    hi = b.get("le", b.get("lt", 1e6))
    if kind is int:
        return st.integers(math.ceil(lo) + ("gt" in b), math.floor(hi) - ("lt" in b))
    return st.floats(lo, hi, exclude_min="gt" in b, exclude_max="lt" in b, allow_nan=False)


@st.composite
def in_range_set(draw) -> tuple[str, Any]:
    key, kind, b = draw(st.sampled_from(NUMERIC))
    return key, draw(_in_range(kind, b))


@st.composite
def out_of_range_set(draw) -> tuple[str, float]:
    key, kind, b = draw(st.sampled_from([f for f in NUMERIC if f[2]]))
    side = draw(st.sampled_from(sorted(b)))
    edge = b[side]
    step = draw(st.integers(1, 10**6))
    value = edge - step if side in ("ge", "gt") else edge + step
    if side in ("gt", "lt") and draw(st.booleans()):
        value = edge  # the open bound itself
    return key, int(value) if kind is int else float(value)


def test_the_schema_has_numeric_fields_to_draw_from():
    assert len(NUMERIC) > 50 and any(b for _, _, b in NUMERIC)


@FAST
@given(in_range_set())
def test_an_in_range_value_set_by_dotted_key_round_trips(kv):
    key, value = kv
    try:
        cfg = load_config(None, [f"{key}={value!r}"])
    except BinsightError as e:  # a cross-field rule (low < high) may still refuse it, naming its section
        assert e.field and key.startswith(e.field.split(".")[0])
        return
    got = _get(cfg, key)
    assert got == value or math.isclose(got, value, rel_tol=1e-12)


@FAST
@given(out_of_range_set())
def test_an_out_of_range_value_is_refused_naming_its_key(kv):
    key, value = kv
    try:
        load_config(None, [f"{key}={value!r}"])
    except BinsightError as e:
        assert key in str(e)
    else:
        raise AssertionError(f"{key}={value} accepted")


@FAST
@given(st.text(max_size=60))
def test_any_set_string_gives_a_config_or_a_named_error(item):
    try:
        load_config(None, [item])
    except BinsightError as e:
        assert e.message


@FAST
@given(st.lists(st.sampled_from(["generate", "train", "validate", "cad", "x", "steps", "seed", "views", "1"]),
                min_size=1, max_size=4), st.integers(-5, 5))
def test_an_unknown_dotted_key_is_refused_and_a_known_one_set(path, value):
    key = ".".join(path)
    try:
        cfg = load_config(None, [f"{key}={value}"])
    except BinsightError as e:
        assert e.field and key.startswith(e.field.split(".")[0])
        return
    assert _get(cfg, key) == value


@FAST
@given(in_range_set(), in_range_set())
def test_the_last_set_of_a_key_wins(a, b):
    key, first = a
    _, second = b
    try:
        cfg = load_config(None, [f"{key}={first!r}", f"{key}={second!r}"])
    except BinsightError:
        return  # second may not suit this key: refusing is fine, accepting the first is not
    got = _get(cfg, key)
    assert got == second or math.isclose(got, second, rel_tol=1e-12)


@FAST
@given(st.text(max_size=200))
def test_any_config_file_text_gives_a_config_or_a_named_error(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("cfg") / "c.yaml"
    p.write_text(text, encoding="utf-8")
    try:
        load_config(p)
    except BinsightError as e:
        assert e.file == str(p)


@FAST
@given(st.lists(in_range_set(), max_size=5))
def test_a_dumped_config_loads_back_equal(sets):
    try:
        cfg = load_config(None, [f"{k}={v!r}" for k, v in sets])
    except BinsightError:
        return
    assert Config.model_validate(yaml.safe_load(yaml.safe_dump(config_to_dict(cfg)))) == cfg


def test_the_drawn_numeric_fields_include_ints_and_floats_of_every_section():
    assert {k.split(".")[0] for k, _, _ in NUMERIC} >= {"cad", "generate", "train", "validate"}
    assert {kind for _, kind, _ in NUMERIC} == {int, float}
