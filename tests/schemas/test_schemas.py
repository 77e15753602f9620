"""Wire models: generated from the registry, defaults equal the dataclasses, round trips."""

from __future__ import annotations

import typing

import pytest
from pydantic import ValidationError

from planners.grid import GridEnv
from planners.params import as_dict, specs
from planners.problem import Problem
from planners.registry import REGISTRY
from planners.runner import run
from schemas.maps import GridMap, PolygonMap
from schemas.requests import REQUEST_MODELS, RequestBase, params_model, parse_request
from schemas.results import PlanResultModel
from service.convert import result_to_wire

GRID_BODY = {
    "map": {"kind": "grid", "rows": ["...", ".#.", "..."], "resolution": 0.5, "origin": [1, 2]},
    "start": [1.25, 2.25],
    "goal": [2.25, 3.25],
    "algorithm": "astar",
    "seed": 9,
}
POLYGON_BODY = {
    "map": {"kind": "polygons", "bounds": [0, 0, 10, 10], "obstacles": [[[3, 3], [6, 3], [5, 6]]]},
    "start": [1, 1],
    "goal": [9, 9],
    "algorithm": "visibility_graph",
    "robot_radius": 0.25,
}


def test_one_request_model_per_registered_planner() -> None:
    assert list(REQUEST_MODELS) == list(REGISTRY)
    for name, model in REQUEST_MODELS.items():
        assert issubclass(model, RequestBase)
        assert typing.get_args(model.model_fields["algorithm"].annotation) == (name,)
        assert model.model_fields["params"].annotation is params_model(REGISTRY[name].params)


@pytest.mark.parametrize("name", list(REGISTRY))
def test_params_defaults_bounds_and_docs_come_from_the_dataclass(name: str) -> None:
    cls = REGISTRY[name].params
    model = params_model(cls)
    assert model().model_dump() == as_dict(cls())
    schema = model.model_json_schema()
    for field, (f, spec) in specs(cls).items():
        prop = schema["properties"][field]
        assert prop["description"] == spec.doc
        assert prop["default"] == f.default
        for bound, key in (
            (spec.ge, "minimum"),
            (spec.le, "maximum"),
            (spec.gt, "exclusiveMinimum"),
            (spec.lt, "exclusiveMaximum"),
        ):
            if bound is not None:
                assert prop[key] == bound
        if spec.choices is not None:
            assert set(prop["enum"]) == set(spec.choices)


@pytest.mark.parametrize("body", [GRID_BODY, POLYGON_BODY], ids=["grid", "polygons"])
def test_request_round_trips(body: dict[str, object]) -> None:
    request = parse_request(body)
    again = parse_request(request.model_dump(mode="json"))
    assert again == request
    assert type(again) is REQUEST_MODELS[str(body["algorithm"])]


def test_map_models_discriminate_on_kind() -> None:
    assert isinstance(parse_request(GRID_BODY).map, GridMap)
    assert isinstance(parse_request(POLYGON_BODY).map, PolygonMap)
    assert parse_request(GRID_BODY).map.shape == (3, 3)  # type: ignore[union-attr]


@pytest.mark.parametrize(
    "change",
    [
        {"start": [float("nan"), 1.0]},
        {"robot_radius": float("inf")},
        {"map": {"kind": "grid", "rows": [".."], "cells": [[0, 0]]}},
        {"map": {"kind": "grid"}},
        {"params": {"heuristic_weight": 0.5}},
        {"params": {"nonsense": 1}},
        {"extra": 1},
    ],
)
def test_invalid_requests_are_rejected(change: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        parse_request({**GRID_BODY, **change})


def test_plan_result_wire_round_trips() -> None:
    problem = Problem(GridEnv.from_rows(["....", ".##.", "...."]), (0.5, 0.5), (3.5, 2.5))
    result = run("astar", problem, seed=4, compare_optimal=True)
    wire = result_to_wire(result)
    model = PlanResultModel.model_validate(wire)
    assert model.model_dump(mode="json") == wire
    assert wire["path"][0] == [0.5, 0.5] and wire["length"] == pytest.approx(result.length)
