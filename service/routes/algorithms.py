"""``GET /v1/algorithms``: the planners and the service limits."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from planners.mapf.registry import DEFAULT_SOLVER, MAPF_REGISTRY
from planners.registry import REGISTRY
from schemas.algorithms import AlgorithmInfo, AlgorithmsResponse, Limits, MapfAlgorithmInfo
from schemas.requests import params_model
from service.settings import Settings

router = APIRouter(prefix="/v1", tags=["planning"])

KINDS = ("grid", "polygons")


def catalogue(settings: Settings) -> AlgorithmsResponse:
    """Every registered planner (registry order) and the limits from ``settings``."""
    infos = []
    for name, spec in REGISTRY.items():
        model = params_model(spec.params)
        infos.append(
            AlgorithmInfo(
                name=name,
                native_kind=spec.kind,
                kinds=[spec.kind, *(k for k in KINDS if k != spec.kind)],
                description=spec.description,
                citation=spec.citation,
                any_angle=spec.any_angle,
                stochastic=spec.stochastic,
                reactive=spec.reactive,
                params_schema=model.model_json_schema(),
                defaults=model().model_dump(),
            )
        )
    mapf = []
    for name, solver in MAPF_REGISTRY.items():
        model = params_model(solver.params)
        mapf.append(
            MapfAlgorithmInfo(
                name=name,
                description=solver.description,
                citation=solver.citation,
                complete=solver.complete,
                optimal=solver.optimal,
                default=name == DEFAULT_SOLVER,
                params_schema=model.model_json_schema(),
                defaults=model().model_dump(),
            )
        )
    limits = Limits(**settings.model_dump(include=set(Limits.model_fields)))
    return AlgorithmsResponse(algorithms=infos, mapf_algorithms=mapf, limits=limits)


@router.get(
    "/algorithms",
    response_model=AlgorithmsResponse,
    summary="List the planners and the limits",
    operation_id="listAlgorithms",
)
async def algorithms(request: Request) -> Any:
    """Every planner with its map kinds, description, citation and params schema; the limits."""
    cached: AlgorithmsResponse | None = getattr(request.app.state, "catalogue", None)
    if cached is None:
        cached = request.app.state.catalogue = catalogue(request.app.state.settings)
    return cached
