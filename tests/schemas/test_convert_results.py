"""``service.convert.jsonable`` / ``result_to_wire``: numpy and NaN to plain JSON."""

from __future__ import annotations

import json
import math

import numpy as np

from planners.problem import Convergence, PlanResult, RawPath, Status
from schemas.results import PlanResultModel
from service.convert import jsonable, result_to_wire


def test_jsonable_converts_numpy_and_non_finite_values() -> None:
    data = {
        "a": np.array([[1.0, np.nan], [np.inf, 2.5]]),
        "b": np.int64(3),
        "c": (np.float32(0.5), [np.array([1, 2], dtype=np.int32)]),
        "d": np.array([True, False]),
        5: math.nan,
    }
    assert jsonable(data) == {
        "a": [[1.0, None], [None, 2.5]],
        "b": 3,
        "c": [0.5, [[1, 2]]],
        "d": [True, False],
        "5": None,
    }
    json.dumps(jsonable(data), allow_nan=False)


def test_result_to_wire_nulls_nan_in_convergence_and_passes_extras() -> None:
    convergence = Convergence(
        best_length=np.array([np.nan, 5.0, 4.0]),
        iteration_best=np.array([np.nan, 5.0, 4.5]),
        mean_length=np.array([np.nan, 6.0, 5.0]),
        arrived_fraction=np.array([0.0, 0.5, 1.0]),
        elapsed_ms=np.array([1.0, 2.0, 3.0]),
    )
    result = PlanResult(
        Status.SOLVED,
        path=np.array([[0.0, 0.0], [3.0, 4.0]]),
        length=5.0,
        turns=0,
        cells=np.array([[0, 0], [4, 3]]),
        raw=RawPath(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]), 7.0, 1),
        convergence=convergence,
        iterations=3,
        best_iteration=3,
        graph={"nodes": np.zeros((2, 2)), "links": [np.array([0, 1])]},
        extras={"steps": np.int64(2), "field": np.ones((2, 2))},
    )
    wire = result_to_wire(result)
    assert wire["convergence"]["iteration"] == [1, 2, 3]
    assert wire["convergence"]["best_length"] == [None, 5.0, 4.0]
    assert wire["raw"] == {"path": [[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]], "length": 7.0, "turns": 1}
    assert wire["graph"] == {"nodes": [[0.0, 0.0], [0.0, 0.0]], "links": [[0, 1]]}
    assert wire["extras"] == {"steps": 2}  # the whole-map field only on request
    assert result_to_wire(result, include_field=True)["extras"]["field"] == [[1.0, 1.0]] * 2
    PlanResultModel.model_validate(wire)
    json.dumps(wire, allow_nan=False)
