"""Routes under /api/sessions: create, list, delete; the control lock; control, operator,
environment; step, pause, resume, reset, e-stop; state and telemetry.

Writes that move the operator or change the session (control, operator, environment,
step, pause, resume, reset, delete; recording start/stop in `routes.recordings`) go through
the control lock (`telesar.api.driving`): 409 naming the holder when another client holds
it. E-stop never needs the lock."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

import anyio.to_thread
from fastapi import APIRouter, Query, Request, Response

from telesar.api import schemas
from telesar.api.deps import ClientHeader, Driven, Entry, LeaseHeader, Manager
from telesar.api.errors import StrictJSONRoute
from telesar.api.estop import estop as fast_estop
from telesar.api.estop import snapshot as snapshot_nowait
from telesar.api.jobs import long_step
from telesar.api.limits import telemetry_charge
from telesar.api.manager import ManagedSession
from telesar.api.state import info_dict, state_dict, state_json
from telesar.api.telemetry_json import cached_body, encode_body
from telesar.control.base import DT
from telesar.errors import ParameterError, StateError

router = APIRouter(prefix="/api/sessions", tags=["sessions"], route_class=StrictJSONRoute)

Responses = dict[int | str, dict[str, Any]]

#: Most numbers one telemetry response may hold (rows x signal widths).
MAX_TELEMETRY_VALUES = 250_000

_404: Responses = {404: {"model": schemas.ErrorBody, "description": "unknown session"}}
_422: Responses = {422: {"model": schemas.ValidationErrorBody, "description": "a value is invalid"}}
_409: Responses = {409: {"model": schemas.ErrorBody, "description": "does not fit the session's state"}}
_LOCK: Responses = {
    409: {"model": schemas.LockConflict, "description": "another client holds the control lock"}
}


@router.post("", status_code=201, response_model=schemas.SessionInfo, responses={**_422, **_409})
async def create_session(manager: Manager, body: schemas.SessionCreate | None = None) -> dict[str, Any]:
    """Create a session; a realtime one starts running at once. 201 with its id and
    viewer_url."""
    entry = await manager.create(body or schemas.SessionCreate())
    return info_dict(entry)


@router.get("", response_model=list[schemas.SessionInfo])
async def list_sessions(manager: Manager) -> list[dict[str, Any]]:
    return [info_dict(e) for e in manager.list()]


@router.get("/{session_id}", response_model=schemas.SessionInfo, responses=_404)
async def get_session(entry: Entry) -> dict[str, Any]:
    return info_dict(entry)


@router.delete("/{session_id}", status_code=204, responses={**_404, **_LOCK})
async def delete_session(entry: Driven, manager: Manager) -> Response:
    """Stop and delete a session and its viewer (its recording is closed first). Guarded
    by the control lock like every other write: 409 naming the holder if another client
    holds it."""
    await manager.delete(entry.id)
    return Response(status_code=204)


# -- the control lock ---------------------------------------------------------------------------
@router.get("/{session_id}/lock", response_model=schemas.LockInfo, responses=_404)
async def get_lock(entry: Entry) -> dict[str, Any]:
    """Who holds the control lock (null: nobody; anyone may write)."""
    return entry.driving.describe()


@router.post("/{session_id}/lock", response_model=schemas.LockGrant, responses={**_404, **_422, **_LOCK})
async def take_lock(entry: Entry, body: schemas.LockRequest, x_telesar_lease: LeaseHeader = None) -> Any:
    """Take the control lock as `client` (renewed if it is yours already; 409 naming the
    holder if another client has it, unless `takeover`). Returns the lease: send it as
    X-Telesar-Lease, or your name as X-Telesar-Client, on writes. It expires after the
    session's operator timeout x the server's lease factor without a write from you."""
    lease = entry.driving.acquire(body.client, "rest", takeover=body.takeover, token=x_telesar_lease)
    return entry.driving.describe(lease, with_token=True)


@router.delete("/{session_id}/lock", status_code=204, responses={**_404, **_LOCK})
async def release_lock(
    entry: Entry, x_telesar_client: ClientHeader = None, x_telesar_lease: LeaseHeader = None
) -> Response:
    """Release the control lock (identify with X-Telesar-Lease or X-Telesar-Client; 409 if
    another client holds it; 204 if nobody does). The master then holds its pose."""
    entry.driving.release_by(x_telesar_client, x_telesar_lease)
    return Response(status_code=204)


# -- inputs -----------------------------------------------------------------------------------
@router.get("/{session_id}/control", response_model=schemas.ControlState, responses=_404)
async def get_control(entry: Entry) -> dict[str, Any]:
    """The law and parameters in effect."""
    return entry.session.control_state()


@router.put("/{session_id}/control", response_model=schemas.ControlState, responses={**_404, **_422, **_LOCK})
async def put_control(entry: Driven, body: schemas.ControlUpdate) -> dict[str, Any]:
    """Switch law and/or change parameters: validated, then applied between two ticks and
    blended in over 0.1 s (a law switch also re-aligns the slave). Parameters not given
    keep their value, or take the new law's defaults. On a 422 nothing changes."""
    return entry.session.set_control(body.law, body.params)


@router.put(
    "/{session_id}/operator", response_model=schemas.OperatorPose, responses={**_404, **_422, **_LOCK}
)
async def put_operator(entry: Driven, body: schemas.OperatorUpdate) -> dict[str, Any]:
    """Set the operator's intended hand pose (operator shoulder frame); the hand moves there
    smoothly and drags the master grip. Omitted wxyz / swivel keep the current goal's."""
    entry.set_goal(body)
    return entry.session.operator_goal()


@router.get("/{session_id}/environment", response_model=schemas.Environment, responses=_404)
async def get_environment(entry: Entry) -> dict[str, Any]:
    return _env(entry.snapshot().environment)


@router.put(
    "/{session_id}/environment", response_model=schemas.Environment, responses={**_404, **_422, **_LOCK}
)
async def put_environment(entry: Driven, body: schemas.EnvironmentSpec) -> dict[str, Any]:
    """Change remote-site options (omitted ones are kept); applied at the next tick."""
    with entry.lock:
        return _env(entry.session.set_environment(**body.model_dump()))


def _env(env: Any) -> dict[str, Any]:
    return {
        "wall": bool(env.wall),
        "wall_x": float(env.wall_x),
        "forearm_weight": bool(env.forearm_weight),
        "partner": bool(env.partner),
    }


# -- time ---------------------------------------------------------------------------------------
@router.post(
    "/{session_id}/step", response_model=schemas.SessionState, responses={**_404, **_422, **_409, **_LOCK}
)
async def step(entry: Driven, body: schemas.StepRequest) -> dict[str, Any]:
    """Advance a manual session by `seconds` of sim time (409 for a realtime, paused or
    faulted session); returns the state after the step."""
    if entry.clock != "manual":
        raise StateError("session has a realtime clock; only manual sessions are stepped")
    n = max(1, round(body.seconds / DT))
    await long_step(entry, n)  # off the loop, in chunks, stopped by a delete (telesar.api.jobs)
    return state_dict(entry)


@router.post("/{session_id}/pause", response_model=schemas.SessionState, responses={**_404, **_LOCK})
async def pause(entry: Driven) -> dict[str, Any]:
    """Stop the session's clock (idempotent)."""
    await anyio.to_thread.run_sync(entry.handle.pause)
    return state_dict(entry)


@router.post("/{session_id}/resume", response_model=schemas.SessionState, responses={**_404, **_LOCK})
async def resume(entry: Driven) -> dict[str, Any]:
    """Restart the session's clock from now (idempotent)."""
    await anyio.to_thread.run_sync(entry.handle.resume)
    return state_dict(entry)


@router.post("/{session_id}/estop", response_model=schemas.SessionState, responses=_404)
async def estop(entry: Entry) -> dict[str, Any]:
    """Emergency stop: torques to damping only, latched until POST .../reset. Anyone may
    e-stop (no control lock, no rate limit)."""
    snap = await fast_estop(entry)  # never waits on the loop for a lock (telesar.api.estop)
    return state_dict(entry, snap)


@router.post("/{session_id}/reset", response_model=schemas.SessionState, responses={**_404, **_LOCK})
async def reset(entry: Driven) -> dict[str, Any]:
    """Back to the home pose at t = 0, fault and e-stop cleared; law, parameters and
    environment are kept."""
    await anyio.to_thread.run_sync(entry.handle.reset)
    return state_dict(entry)


# -- outputs -------------------------------------------------------------------------------------
@router.get("/{session_id}/state", response_model=schemas.SessionState, responses=_404)
async def get_state(entry: Entry) -> Response:
    """The latest consistent state (frames and signs: see the schema)."""
    snap = await snapshot_nowait(entry)  # no lock wait on the loop
    # The text its streams send (encoded once per snapshot), not re-validated per request.
    return Response(state_json(entry, snap), media_type="application/json")


@router.get(
    "/{session_id}/telemetry",
    response_model=schemas.Telemetry,
    responses={
        **_404,
        **_422,
        200: {
            "content": {"text/csv": {}, "application/vnd.apache.parquet": {}},
            "description": "the window: JSON, or a CSV / Parquet table (format=csv|parquet)",
        },
        429: {"model": schemas.ErrorBody, "description": "telemetry budget spent"},
    },
)
async def get_telemetry(
    entry: Entry,
    request: Request,
    seconds: Annotated[
        float, Query(gt=0, le=3600, allow_inf_nan=False, description="window length [s] (at most the buffer)")
    ] = 1.0,
    hz: Annotated[
        float,
        Query(
            ge=0.1, le=1000, allow_inf_nan=False, description="row rate [Hz], 0.1..1000; 1000 = every tick"
        ),
    ] = 1000.0,
    fields: Annotated[str | None, Query(description="comma-separated signal names; all if omitted")] = None,
    format: Annotated[
        Literal["json", "csv", "parquet"],
        Query(
            description="json (this schema), csv or parquet (a table: one column per component, with units)"
        ),
    ] = "json",
) -> Response:
    """The recent telemetry window as arrays, oldest row first, downsampled to `hz`; as
    JSON, or as a CSV / Parquet file to download (`telesar.api.telemetry_export`); at most
    MAX_TELEMETRY_VALUES numbers (~2.5 MB of JSON)."""
    charge = telemetry_charge(request)  # a budget of numbers per second per client (telesar.api.limits)
    async with request.app.state.telemetry:  # one body at a time: bounded CPU and memory
        if format != "json":
            return await anyio.to_thread.run_sync(_telemetry_file, entry, seconds, hz, fields, format, charge)
        body = await anyio.to_thread.run_sync(_telemetry_json, entry, seconds, hz, fields, charge)
    return Response(body, media_type="application/json")


def _telemetry_file(
    entry: ManagedSession,
    seconds: float,
    hz: float,
    fields: str | None,
    fmt: str,
    charge: Callable[[int], None] | None = None,
) -> Response:
    from telesar.api import telemetry_export

    names, window, stride = _telemetry_window(entry, seconds, hz, fields, charge)
    kept = {name: window[name] for name in names}
    rate = 1.0 / (stride * DT)
    data = telemetry_export.to_csv(kept) if fmt == "csv" else telemetry_export.to_parquet(kept, rate)
    name = f"telemetry-{entry.id}-t{entry.session.t:.3f}.{fmt}"
    return Response(
        data,
        media_type=telemetry_export.MEDIA_TYPES[fmt],
        headers={"content-disposition": f'attachment; filename="{name}"'},
    )


def _telemetry_json(
    entry: ManagedSession,
    seconds: float,
    hz: float,
    fields: str | None,
    charge: Callable[[int], None] | None = None,
) -> bytes:
    """The JSON body (worker thread): charged per request, built in bounded chunks and
    shared while the window has not moved on (`telesar.api.telemetry_json`)."""
    names, rows, stride = _telemetry_plan(entry, seconds, hz, fields, charge)

    def build() -> bytes:
        window = entry.session.telemetry_with_energy(rows, stride)  # only the rows sent
        known = {**entry.session.telemetry.fields, **entry.session.energy_telemetry.fields}
        data = {n: (window[n][:, 0] if window[n].shape[1] == 1 else window[n]) for n in names}
        head = {
            "hz": 1.0 / (stride * DT),
            "rows": len(window["t"]),
            "fields": {name: known[name] for name in names},
        }
        return encode_body(head, data)

    return cached_body(entry, (rows, stride, tuple(names)), build)


def _telemetry_window(
    entry: ManagedSession,
    seconds: float,
    hz: float,
    fields: str | None,
    charge: Callable[[int], None] | None = None,
) -> tuple[list[str], dict[str, Any], int]:
    """Validate a telemetry request (and charge the client's budget); the signals asked
    for, the window (every stride-th row, ending at the newest) and the stride."""
    names, rows, stride = _telemetry_plan(entry, seconds, hz, fields, charge)
    # With the network and energy-meter signals (telesar.sim.session.ENERGY_FIELDS), same rows.
    return names, entry.session.telemetry_with_energy(rows, stride), stride


def _telemetry_plan(
    entry: ManagedSession,
    seconds: float,
    hz: float,
    fields: str | None,
    charge: Callable[[int], None] | None = None,
) -> tuple[list[str], int, int]:
    """Validate a telemetry request (and charge the client's budget): the signals asked
    for, the rows of the window [ticks] and the stride [ticks]."""
    tl = entry.session.telemetry
    limit = tl.capacity * DT
    if seconds > limit + 1e-9:
        raise ParameterError(
            "seconds", f"{seconds:g} s is longer than the buffer", f"0 < seconds <= {limit:g} s"
        )
    known = {**tl.fields, **entry.session.energy_telemetry.fields}
    names = list(known)
    if fields is not None:
        wanted = [f.strip() for f in fields.split(",") if f.strip()]
        unknown = [f for f in wanted if f not in known]
        if unknown or not wanted:
            raise ParameterError("fields", f"unknown signal(s) {unknown or fields!r}", ", ".join(names))
        names = wanted
    stride = max(1, round(1.0 / (hz * DT)))
    rows = round(seconds / DT)
    out_rows = -(-min(rows, tl.count, tl.capacity) // stride)
    values = out_rows * sum(known[n] for n in names)
    if values > MAX_TELEMETRY_VALUES:
        raise ParameterError(
            "seconds",
            f"{values} values requested (ask for fewer seconds, a lower hz or fewer fields)",
            f"at most {MAX_TELEMETRY_VALUES} values",
        )
    if charge is not None:
        charge(values)
    return names, rows, stride
