"""Hypothesis strategies built from the pydantic message models themselves (so a new field is
covered without touching the tests)."""

from __future__ import annotations

import types
import typing
from typing import Any, Literal, Union, get_args, get_origin

import annotated_types as at
from hypothesis import strategies as st
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

TEXT = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=20)


def _bounds(meta: list[Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for m in meta:
        if isinstance(m, at.Ge):
            out["min_value"] = m.ge
        elif isinstance(m, at.Gt):
            out["min_value"], out["exclude_min"] = m.gt, True
        elif isinstance(m, at.Le):
            out["max_value"] = m.le
        elif isinstance(m, at.Lt):
            out["max_value"], out["exclude_max"] = m.lt, True
        elif isinstance(m, at.MinLen):
            out["min_size"] = m.min_length
    return out


def for_annotation(ann: Any, meta: list[Any] | None = None) -> st.SearchStrategy:
    meta = list(meta or [])
    origin = get_origin(ann)
    if origin is typing.Annotated:
        base, *extra = get_args(ann)
        return for_annotation(base, meta + [m for e in extra for m in (getattr(e, "metadata", None) or [e])])
    if origin is Literal:
        return st.sampled_from(get_args(ann))
    if origin in (Union, types.UnionType):
        return st.one_of([for_annotation(a, meta if a is not type(None) else None) for a in get_args(ann)])
    if origin is tuple:
        return st.tuples(*(for_annotation(a) for a in get_args(ann)))
    if origin is list:
        return st.lists(for_annotation(get_args(ann)[0]), max_size=3)
    if origin is dict:
        k, v = get_args(ann)
        return st.dictionaries(for_annotation(k), for_annotation(v), max_size=3)
    if ann is type(None):
        return st.none()
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return for_model(ann)
    b = _bounds(meta)
    if ann is bool:
        return st.booleans()
    if ann is int:
        lo = b.get("min_value", -(2**31))
        lo = lo + 1 if b.get("exclude_min") else lo
        hi = b.get("max_value", 2**62)
        hi = hi - 1 if b.get("exclude_max") else hi
        return st.integers(lo, hi)
    if ann is float:
        kw = {k: v for k, v in b.items() if k in ("min_value", "max_value", "exclude_min", "exclude_max")}
        return st.floats(allow_nan=False, allow_infinity=False, width=64, **kw)
    if ann is str:
        return st.text(min_size=b.get("min_size", 0), max_size=20)
    if ann is bytes:
        return st.binary(max_size=64)
    raise TypeError(f"no strategy for {ann!r}")


def for_field(field: FieldInfo) -> st.SearchStrategy:
    return for_annotation(field.annotation, field.metadata)


def for_model(model: type[BaseModel]) -> st.SearchStrategy:
    fields = {
        (f.alias or name): for_field(f)
        for name, f in model.model_fields.items()
        if name not in ("schema_version", "kind")
    }
    # field by field, then the model's own checks (a payload's size against its image size)
    return st.fixed_dictionaries(fields).filter(lambda kw: _valid(model, kw)).map(lambda kw: model.model_validate(kw))


def _valid(model: type[BaseModel], kw: dict[str, Any]) -> bool:
    try:
        model.model_validate(kw)
    except ValidationError:
        return False
    return True
