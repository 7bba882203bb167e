"""docs/config.md from the schema: every key, its default, its range and its one-line description."""

from __future__ import annotations

import json
import typing
from collections.abc import Iterator
from typing import Any

from annotated_types import Ge, Gt, Le, Lt, MaxLen, MultipleOf
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from binsight.config.schema import Config

HEADER = """# Configuration reference

Generated from the schema (`binsight/config/`) by `binsight config --docs docs/config.md`; `make test` fails
when this file is stale. Every command takes `--config FILE` (a YAML preset, see `configs/`) and any number of
`--set dotted.key=value`; `binsight config --show` prints the resolved config a run will use. Unknown keys
and out-of-range values are errors naming the key.
"""


def _section(annotation: Any) -> type[BaseModel] | None:
    return annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else None


def _item_section(annotation: Any) -> type[BaseModel] | None:
    """The section of a list of sections (e.g. recipe.fine_tunes)."""
    args = typing.get_args(annotation) if typing.get_origin(annotation) is list else ()
    return _section(args[0]) if args else None


def _range(info: FieldInfo) -> str:
    """The allowed values: bounds, choices, multiples."""
    parts = []
    for m in info.metadata:
        for kind, attr, op in ((Ge, "ge", ">="), (Gt, "gt", ">"), (Le, "le", "<="), (Lt, "lt", "<")):
            if isinstance(m, kind):
                parts.append(f"{op} {getattr(m, attr)}")
        if isinstance(m, MultipleOf):
            parts.append(f"multiple of {m.multiple_of}")
        if isinstance(m, MaxLen):
            parts.append(f"at most {m.max_length} items")
    choices = list(_literals(info.annotation))
    if choices:
        parts.insert(0, " \\| ".join(str(c) for c in choices))
    return ", ".join(parts)


def _literals(annotation: Any) -> Iterator[Any]:
    if typing.get_origin(annotation) is typing.Literal:
        yield from typing.get_args(annotation)
        return
    for arg in typing.get_args(annotation):
        yield from _literals(arg)


def _default(value: Any) -> str:
    if value is PydanticUndefined:
        return "required"
    if isinstance(value, BaseModel):
        value = value.model_dump(mode="json")
    text = json.dumps(value, default=str)
    return f"`{text}`"


def _rows(model: type[BaseModel], prefix: str) -> Iterator[tuple[str, type[BaseModel] | None, FieldInfo]]:
    for name, info in model.model_fields.items():
        key = f"{prefix}{info.alias or name}"
        yield key, _section(info.annotation), info


def _table(model: type[BaseModel], prefix: str, values: BaseModel | None) -> Iterator[str]:
    """One table per section; defaults are read off the default instance (a section's default may differ
    from its class's, as train.detector's)."""
    leaves = [(k, i) for k, s, i in _rows(model, prefix) if s is None]
    names = {f"{prefix}{i.alias or n}": n for n, i in model.model_fields.items()}
    doc = (model.__doc__ or "").strip().splitlines()
    title = prefix.rstrip(".") or "(top level)"
    if leaves:
        yield f"\n## `{title}`\n"
        if doc and model is not Config:
            yield f"{doc[0]}\n"
        yield "| key | default | range | what it does |"
        yield "|---|---|---|---|"
        for key, info in leaves:
            default = getattr(values, names[key]) if values is not None else info.get_default(call_default_factory=True)
            yield f"| `{key}` | {_default(default)} | {_range(info)} | {info.description or ''} |"
    for key, sub, info in _rows(model, prefix):
        if sub is not None:
            yield from _table(sub, key + ".", getattr(values, names[key]) if values is not None else None)
        elif (item := _item_section(info.annotation)) is not None:
            yield from _table(item, key + "[].", None)


def config_reference() -> str:
    """The whole reference as Markdown."""
    return HEADER + "\n".join(_table(Config, "", Config())) + "\n"


def undocumented_keys(model: type[BaseModel] = Config, prefix: str = "") -> list[str]:
    """Keys without a description (each key must say in one line what it does)."""
    missing = []
    for key, sub, info in _rows(model, prefix):
        if sub is not None:
            missing += undocumented_keys(sub, key + ".")
            continue
        if (item := _item_section(info.annotation)) is not None:
            missing += undocumented_keys(item, key + "[].")
        if not info.description:
            missing.append(key)
    return missing
