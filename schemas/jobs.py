"""Wire models of planning jobs: ``Job`` (one job), ``JobSummary`` (list items), ``JobPage``."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from schemas.batch import BatchResult
from schemas.mapf import MapfResultModel
from schemas.problems import ProblemDetails
from schemas.results import PlanResultModel

JobStateName = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class JobProgress(BaseModel):
    """The latest iteration a running planner reported."""

    iteration: int = Field(ge=0, description="Iterations completed (1-based).")
    best_length: float | None = Field(
        description="Length of the best final-stage path so far (after smoothing/refine: the "
        "quantity the result's length measures), metres; null before the first."
    )
    best_walk_length: float | None = Field(
        default=None,
        description="Length of the shortest raw walk (before any stage) so far, metres.",
    )
    elapsed_ms: float = Field(ge=0, description="Milliseconds since the planner started.")


class JobSummary(BaseModel):
    """A job without its result (list items, SSE ``state`` events)."""

    model_config = ConfigDict(title="JobSummary")

    id: str = Field(description="Job id (UUID); the job is at /v1/jobs/{id}.")
    state: JobStateName = Field(
        description="queued → running → succeeded | failed | cancelled (running → queued again "
        "when its worker process died and the job is retried)."
    )
    algorithm: str = Field(description="The planner the job runs.")
    created_at: datetime = Field(description="When the job was accepted (UTC).")
    started_at: datetime | None = Field(None, description="When its latest attempt started.")
    finished_at: datetime | None = Field(None, description="When it reached a final state.")
    expires_at: datetime | None = Field(
        None, description="When a finished job is forgotten (404 from then on)."
    )
    attempts: int = Field(ge=0, description="Times the job was handed to a worker process.")
    cancel_requested: bool = Field(False, description="A cancel was asked for.")
    progress: JobProgress | None = Field(None, description="Latest progress of a running job.")
    error: ProblemDetails | None = Field(
        None, description="Why a failed or cancelled job did not succeed (RFC 9457)."
    )


class Job(JobSummary):
    """A job: state, progress, and the result (with the full convergence history) or error."""

    model_config = ConfigDict(title="Job")

    result: PlanResultModel | MapfResultModel | BatchResult | None = Field(
        None,
        description="The plan of a succeeded job; a cancelled one keeps the convergence "
        "history it had.",
    )


class JobPage(BaseModel):
    """One page of jobs, newest first."""

    items: list[JobSummary]
    next_cursor: str | None = Field(
        None, description="Pass as ?cursor= to get the next (older) page; null on the last."
    )
