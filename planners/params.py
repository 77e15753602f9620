"""Planner parameters: defaults, bounds and one-line docs, declared once.

Every planner has a frozen dataclass of parameters whose fields are declared with ``param``.
The API schema (``schemas.requests``) and ``GET /v1/algorithms`` are generated from these
declarations, and ``build_params`` validates a plain dict against them for direct callers, so
defaults and bounds never drift between code, schema and docs.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass
from typing import Any, TypeVar

from planners.problem import InvalidInput

P = TypeVar("P")


@dataclass(frozen=True)
class ParamSpec:
    doc: str
    ge: float | None = None
    le: float | None = None
    gt: float | None = None
    lt: float | None = None
    choices: tuple[Any, ...] | None = None


def param(
    default: Any,
    *,
    doc: str,
    ge: float | None = None,
    le: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
) -> Any:
    """Declare one parameter field: its default, bounds and one-line doc."""
    spec = ParamSpec(doc=doc, ge=ge, le=le, gt=gt, lt=lt, choices=choices)
    return dataclasses.field(default=default, metadata={"param": spec})


@dataclass(frozen=True)
class NoParams:
    """For planners without tunable parameters."""


def specs(cls: type) -> dict[str, tuple[dataclasses.Field[Any], ParamSpec]]:
    out: dict[str, tuple[dataclasses.Field[Any], ParamSpec]] = {}
    for f in dataclasses.fields(cls):
        spec = f.metadata.get("param")
        if not isinstance(spec, ParamSpec):
            raise TypeError(f"{cls.__name__}.{f.name} must be declared with param()")
        out[f.name] = (f, spec)
    return out


def _check(name: str, value: Any, default: Any, spec: ParamSpec) -> Any:
    where = f"params.{name}"
    if spec.choices is not None:
        if value not in spec.choices:
            raise InvalidInput(
                f"Parameter '{name}' has value {value!r}; expected one of {list(spec.choices)}.",
                field=where,
            )
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InvalidInput(
                f"Parameter '{name}' has value {value!r}; not a boolean.", field=where
            )
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise InvalidInput(
                    f"Parameter '{name}' has value {value!r}; not an integer.", field=where
                )
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidInput(
                f"Parameter '{name}' has value {value!r}; not a number.", field=where
            )
        value = float(value)
        if not math.isfinite(value):
            raise InvalidInput(f"Parameter '{name}' has value {value!r}; not finite.", field=where)
    bounds = (
        (spec.ge, operator.ge, ">="),
        (spec.le, operator.le, "<="),
        (spec.gt, operator.gt, ">"),
        (spec.lt, operator.lt, "<"),
    )
    for bound, ok, sign in bounds:
        if bound is not None and not ok(value, bound):
            raise InvalidInput(
                f"Parameter '{name}' has value {value!r}; must be {sign} {bound}.", field=where
            )
    return value


def build_params(cls: type[P], values: dict[str, Any] | None = None) -> P:
    """Validate ``values`` against ``cls``'s declarations and build the params object."""
    values = dict(values or {})
    declared = specs(cls)
    unknown = sorted(set(values) - set(declared))
    if unknown:
        raise InvalidInput(
            f"Unknown parameter(s) {unknown}; {cls.__name__} accepts {sorted(declared)}.",
            field=f"params.{unknown[0]}",
        )
    checked = {}
    for name, (f, spec) in declared.items():
        if name in values:
            checked[name] = _check(name, values[name], f.default, spec)
    return cls(**checked)


def as_dict(params: Any) -> dict[str, Any]:
    return dataclasses.asdict(params)
