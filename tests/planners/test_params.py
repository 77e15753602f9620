from __future__ import annotations

from dataclasses import dataclass

import pytest

from planners.params import as_dict, build_params, param, specs
from planners.problem import InvalidInput
from planners.registry import REGISTRY


@dataclass(frozen=True)
class Example:
    ants: int = param(20, ge=1, le=1000, doc="Ants per iteration.")
    alpha: float = param(1.0, ge=0.0, doc="Pheromone exponent α.")
    mode: str = param("seed", choices=("seed", "uniform"), doc="Initial pheromone.")
    smooth: bool = param(False, doc="Smooth the path.")


def test_defaults_and_overrides() -> None:
    assert as_dict(build_params(Example)) == {
        "ants": 20,
        "alpha": 1.0,
        "mode": "seed",
        "smooth": False,
    }
    built = build_params(Example, {"ants": 5, "alpha": 2, "mode": "uniform", "smooth": True})
    assert built == Example(5, 2.0, "uniform", True)
    assert isinstance(built.alpha, float)


@pytest.mark.parametrize(
    ("values", "fragment"),
    [
        ({"ants": 0}, "must be >= 1"),
        ({"ants": 1.5}, "not an integer"),
        ({"ants": True}, "not an integer"),
        ({"alpha": float("nan")}, "not finite"),
        ({"alpha": "x"}, "not a number"),
        ({"mode": "other"}, "expected one of"),
        ({"smooth": 1}, "not a boolean"),
        ({"beta": 1}, "Unknown parameter"),
    ],
)
def test_bad_values_name_the_parameter(values: dict[str, object], fragment: str) -> None:
    with pytest.raises(InvalidInput) as info:
        build_params(Example, values)
    assert fragment in str(info.value)
    assert info.value.field.startswith("params.")


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_registered_params_class_is_declared(name: str) -> None:
    spec = REGISTRY[name]
    declared = specs(spec.params)
    for field_name, (_, meta) in declared.items():
        assert meta.doc.strip(), f"{name}.{field_name} needs a one-line doc"
    build_params(spec.params, spec.warm_params)  # warm-up params are valid
