"""Experiments as jobs: POST /api/experiments/{name} answers 202 at once with a job; the
client polls GET /api/experiments/jobs/{id} (status, elapsed time, then the result) and
may cancel it with DELETE.

Each job runs `telesar.experiments.registry.run(name)` in its own process (spawned: the
server's threads are not copied), so it never holds the server's GIL, and cancelling or
stopping the server ends it at once (the process is terminated). One job runs at a time
(each keeps a core busy); at most `MAX_JOBS` are kept (the oldest finished ones are
forgotten) and at most `MAX_QUEUED` wait.
"""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing
import os
import secrets
import time
from dataclasses import dataclass, field
from typing import Any, Literal

from fastapi import APIRouter, HTTPException, Request, Response
from pydantic import BaseModel, Field

from telesar.api import schemas
from telesar.api.errors import StrictJSONRoute
from telesar.api.jsonutil import SafeJSONResponse

router = APIRouter(prefix="/api/experiments", tags=["experiments"], route_class=StrictJSONRoute)

Status = Literal["queued", "running", "done", "failed", "cancelled"]
MAX_JOBS = 32
MAX_QUEUED = 8
#: How often [s] a running job's process is polled.
POLL = 0.2


class JobInfo(BaseModel):
    """An experiment job. `result` (when done) is the object `telesar experiment NAME --json`
    prints: {"experiment", "metrics", "paper", ...}."""

    id: str = Field(description="job id")
    experiment: str = Field(description="experiment name (E1..E5)")
    status: Status = Field(description="queued, running, done, failed or cancelled")
    created: float = Field(description="Unix time [s]")
    elapsed_s: float = Field(description="run time so far [s] (0 while queued)")
    url: str = Field(description="GET it to poll; DELETE it to cancel")
    error: str | None = Field(default=None, description="why it failed")
    result: dict[str, Any] | None = Field(default=None, description="the experiment's result, once done")


def _child(name: str, conn: Any, cpus: set[int] | None = None) -> None:
    """The job's process: run the experiment, send ("ok", result) or ("error", text).
    `cpus`: the server's CPUs, all of which the job may use (it inherits the CPUs of the
    event loop's thread, which `telesar.sim.cpu_split` may have confined to the rest of the
    workers'); it also drops the server's raised priority: long work, not real time."""
    if cpus:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, cpus)
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, max(0, os.getpriority(os.PRIO_PROCESS, 0)))
    try:
        from telesar.experiments import registry

        conn.send(("ok", registry.run(name)))
    except BaseException as exc:  # reported to the job, never raised
        conn.send(("error", f"{type(exc).__name__}: {exc}".splitlines()[0][:500]))
    finally:
        conn.close()


@dataclass
class Job:
    id: str
    experiment: str
    status: Status = "queued"
    created: float = field(default_factory=time.time)
    started: float | None = None  # monotonic [s]
    finished: float | None = None
    result: Any = None
    error: str | None = None
    process: Any = None
    task: asyncio.Task[None] | None = None

    def info(self, with_result: bool = True) -> dict[str, Any]:
        end = self.finished if self.finished is not None else time.monotonic()
        return {
            "id": self.id,
            "experiment": self.experiment,
            "status": self.status,
            "created": self.created,
            "elapsed_s": 0.0 if self.started is None else round(end - self.started, 3),
            "url": f"/api/experiments/jobs/{self.id}",
            "error": self.error,
            "result": self.result if with_result else None,
        }


class Jobs:
    """The experiment jobs of one server (create in its event loop)."""

    def __init__(self, cpus: set[int] | None = None) -> None:
        self.jobs: dict[str, Job] = {}
        self._one = asyncio.Semaphore(1)
        self.cpus = cpus  # the CPUs a job's process may use (`_child`)

    def submit(self, name: str) -> Job:
        waiting = sum(j.status in ("queued", "running") for j in self.jobs.values())
        if waiting >= MAX_QUEUED:
            raise HTTPException(429, f"{waiting} experiment jobs are queued or running; wait or cancel one")
        job = Job(secrets.token_hex(6), name)
        self.jobs[job.id] = job
        done = [j for j in self.jobs.values() if j.status not in ("queued", "running")]
        for old in done[: max(0, len(self.jobs) - MAX_JOBS)]:
            del self.jobs[old.id]
        job.task = asyncio.get_running_loop().create_task(self._run(job))
        return job

    async def _run(self, job: Job) -> None:
        async with self._one:
            if job.status != "queued":
                return
            ctx = multiprocessing.get_context("spawn")
            parent, child = ctx.Pipe(duplex=False)
            job.process = ctx.Process(target=_child, args=(job.experiment, child, self.cpus), daemon=True)
            job.status, job.started = "running", time.monotonic()
            try:
                job.process.start()
                child.close()
                while not parent.poll():
                    if not job.process.is_alive() and not parent.poll():
                        raise RuntimeError(f"the experiment process ended with code {job.process.exitcode}")
                    await asyncio.sleep(POLL)
                kind, value = parent.recv()
                if kind == "ok":
                    job.status, job.result = "done", value
                else:
                    job.status, job.error = "failed", str(value)
            except asyncio.CancelledError:
                job.status = "cancelled"
                raise
            except Exception as exc:
                if job.status == "running":
                    job.status, job.error = "failed", str(exc)
            finally:
                job.finished = time.monotonic()
                self._end(job)
                parent.close()

    @staticmethod
    def _end(job: Job) -> None:
        p = job.process
        if p is not None and p.is_alive():
            p.terminate()
            p.join(1.0)
            if p.is_alive():
                p.kill()

    def cancel(self, job: Job) -> None:
        if job.status in ("queued", "running"):
            job.status = "cancelled"
            job.finished = time.monotonic()
            self._end(job)
            if job.task is not None:
                job.task.cancel()

    async def close(self) -> None:
        """Cancel every job (server shutdown)."""
        for job in list(self.jobs.values()):
            self.cancel(job)
        for job in list(self.jobs.values()):
            if job.task is not None:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await job.task


def _jobs(request: Request) -> Jobs:
    jobs = getattr(request.app.state, "experiment_jobs", None)
    if jobs is None:
        jobs = request.app.state.experiment_jobs = Jobs()
    return jobs


def _job(request: Request, job_id: str) -> Job:
    job = _jobs(request).jobs.get(job_id)
    if job is None:
        raise HTTPException(404, f"unknown experiment job {job_id!r} (GET /api/experiments/jobs lists them)")
    return job


_404: dict[int | str, dict[str, Any]] = {
    404: {"model": schemas.ErrorBody, "description": "unknown experiment or job"}
}


@router.post(
    "/{name}",
    status_code=202,
    response_model=JobInfo,
    responses={**_404, 429: {"model": schemas.ErrorBody, "description": "too many jobs waiting"}},
)
async def run_experiment(name: str, request: Request) -> Response:
    """Start one experiment headless (deterministic; seconds to a minute): 202 with the job
    to poll (GET its url) until status is done (result), failed (error) or cancelled."""
    from telesar.experiments import registry

    try:
        names = registry.names()
    except ImportError as exc:
        raise HTTPException(503, f"experiments are not available: {exc}") from None
    if name not in names:
        raise HTTPException(404, f"unknown experiment {name!r}; valid: {', '.join(names)}")
    job = _jobs(request).submit(name)
    return SafeJSONResponse(job.info(), status_code=202, headers={"Location": job.info()["url"]})


@router.get("/jobs", response_model=list[JobInfo])
async def list_jobs(request: Request) -> Response:
    """The jobs kept (without their results)."""
    return SafeJSONResponse([j.info(with_result=False) for j in _jobs(request).jobs.values()])


@router.get("/jobs/{job_id}", response_model=JobInfo, responses=_404)
async def get_job(job_id: str, request: Request) -> Response:
    """A job: its status and elapsed time, and its result once done."""
    return SafeJSONResponse(_job(request, job_id).info())


@router.delete("/jobs/{job_id}", status_code=204, responses=_404)
async def cancel_job(job_id: str, request: Request) -> Response:
    """Cancel a queued or running job (its process is ended); a finished one is kept."""
    _jobs(request).cancel(_job(request, job_id))
    return Response(status_code=204)
