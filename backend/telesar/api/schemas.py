"""Request and response bodies of the REST API, with SI units on every field.

Frames and signs (as `telesar.sim.snapshot` states them):
- master pose: the grip (master_wrist site) in the operator's shoulder frame; slave pose:
  the wrist (slave_wrist site) in the slave's shoulder frame; x forward, y left, z up [m].
  In the `dual_master` scenario the right master is the master and the left master the
  (virtual) slave, each pose in its own arm's shoulder/task frame.
- F_o (`forces.operator`): the wrench the operator's hand applies to the master grip, as
  the grip's F/T sensor measures it (filtered), operator shoulder-frame axes, about the
  grip point: force [N] x y z, then torque [N m] x y z.
- F_e (`forces.environment`): the wrench the slave applies to its environment (the
  negative of what acts on the slave's hand), slave shoulder-frame axes, about the wrist
  point. Steady contact under the impedance law gives F_o = F_e (eq 5).
- Orientations are unit quaternions (w, x, y, z).

(long because every body of the API is declared here, one small model per body, as the
FastAPI template keeps them: the routes and the OpenAPI page read one module)
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from telesar.api.head_schemas import HeadState

Vec3 = list[float]

#: Largest quaternion entry accepted before normalisation (bigger ones overflow the norm).
QUAT_MAX = 1000.0


class _Request(BaseModel):
    """Requests: unknown fields, non-finite numbers and type coercion are rejected."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class _Response(BaseModel):
    model_config = ConfigDict(extra="forbid")


# -- requests -------------------------------------------------------------------------------
class EnvironmentSpec(_Request):
    """Remote-site options. Omitted fields keep their value (defaults at creation)."""

    wall: bool | None = Field(default=None, description="a wall in front of the slave (default true)")
    wall_x: float | None = Field(
        default=None,
        ge=0.2,
        le=0.9,
        description="x [m] of the wall face in the slave's shoulder frame (dual_master: the "
        "left arm's task frame); 0.2 <= wall_x <= 0.9 m, default 0.49 m",
    )
    forearm_weight: bool | None = Field(
        default=None, description="a 0.5 kg weight on the slave's forearm (default false)"
    )
    partner: bool | None = Field(
        default=None, description="the handshake partner's hand (telesar scenario only; default false)"
    )


Params = dict[str, list[float] | float]

_PARAMS_DOC = (
    "law parameters by name: 6-vectors (translation x y z, then rotation x y z) or scalars; "
    "units and ranges per law in GET /api/laws (e.g. impedance M [kg, kg m^2], "
    "B [N s/m, N m s/rad], K [N/m, N m/rad])"
)


class SessionCreate(_Request):
    """A new session."""

    scenario: Literal["telesar", "dual_master"] = Field(
        default="telesar",
        description="telesar: 6-DOF master -> 7-DOF slave; dual_master: right master drives "
        "the left master as a virtual slave (experiments 1-3)",
    )
    law: str | None = Field(default=None, description="control law name (GET /api/laws); default impedance")
    params: Params | None = Field(default=None, description=_PARAMS_DOC)
    clock: Literal["realtime", "manual"] = Field(
        default="realtime",
        description="realtime: paced at 1 kHz against the wall clock; manual: advances only by POST .../step",
    )
    seed: int = Field(default=0, ge=0, le=2**32 - 1, description="seed of the sensor noise")
    axes: Literal["all", "yaw"] = Field(
        default="all", description="dual_master only: all six axes, or the shoulder yaw alone (E1)"
    )
    environment: EnvironmentSpec = Field(
        default_factory=lambda: EnvironmentSpec(), description="remote-site options"
    )
    telemetry_seconds: float | None = Field(
        default=None,
        ge=0.1,
        le=3600,
        allow_inf_nan=False,
        description="telemetry buffer [s], 0.1..3600 (GET .../telemetry serves at most this much; ~0.9 MB per "
        "second); omitted: the server's TELESAR_TELEMETRY_SECONDS; at most its "
        "TELESAR_MAX_TELEMETRY_SECONDS",
    )
    engine: Literal["compiled", "python"] | None = Field(
        default=None,
        description="the tick's engine: compiled (C, the default where it is built) or python (the reference)",
    )


class ControlUpdate(_Request):
    """A law and/or parameter change, applied atomically at the next tick boundary and
    blended in over 0.1 s. Parameters not given keep their value (or the new law's
    default when the law changes)."""

    law: str | None = Field(default=None, description="control law name; omitted: keep the current law")
    params: Params | None = Field(default=None, description=_PARAMS_DOC)


class OperatorUpdate(_Request):
    """The operator's intended hand pose, in the operator's shoulder frame (x forward,
    y left, z up); smoothed into the 1 kHz loop."""

    position: list[Annotated[float, Field(ge=-1.0, le=1.0)]] = Field(
        min_length=3, max_length=3, description="grip position [m], |position| <= 1 m"
    )
    wxyz: list[Annotated[float, Field(ge=-QUAT_MAX, le=QUAT_MAX)]] | None = Field(
        default=None,
        min_length=4,
        max_length=4,
        description="grip orientation, quaternion (w, x, y, z), not all zero, entries within "
        "+-1000, normalised by the server; omitted: keep the current goal",
    )
    swivel: float | None = Field(
        default=None,
        ge=-3.141592653589793,
        le=3.141592653589793,
        description="elbow swivel angle [rad], -pi..pi; omitted: keep the current goal",
    )
    max_speed: float | None = Field(
        default=None,
        gt=0,
        le=1.5,
        allow_inf_nan=False,
        description="fastest the hand target may move toward this goal [m/s], 0 < max_speed <= 1.5 "
        "(the default cap); a gentle move for a large jump",
    )
    ramp_time: float | None = Field(
        default=None,
        gt=0,
        le=60,
        allow_inf_nan=False,
        description="or: take this long [s] to get there (0 < ramp_time <= 60 s; sets the speed "
        "cap to distance / ramp_time); not with max_speed",
    )


class LockRequest(_Request):
    """Take the session's control lock (one driver per session; see DELETE to release)."""

    client: str = Field(
        pattern=r"^[A-Za-z0-9][A-Za-z0-9 ._:@+-]{0,63}$",
        description="who drives: 1-64 letters, digits, space or ._:@+- (shown as `driver` in "
        "the state); send it as X-Telesar-Client (or the lease as X-Telesar-Lease) on writes",
    )
    takeover: bool = Field(default=False, description="take the lock even if another client holds it")


class RecordingAction(_Request):
    """Start or stop the session's recording."""

    action: Literal["start", "stop"] = Field(description="start a new recording, or stop the one in progress")
    eyes_hz: float | None = Field(
        default=None,
        ge=0.1,
        le=10,
        description="start only: also record both eyes' images (JPEG, /telesar/eyes/*) at this rate [Hz], 0.1 <= hz <= 10",
    )
    eyes_width: int = Field(default=320, ge=16, le=1280, description="eye image width [px]")
    eyes_height: int = Field(default=240, ge=16, le=960, description="eye image height [px]")


class StepRequest(_Request):
    """Advance a manual session."""

    seconds: float = Field(
        gt=0.0, le=60.0, description="sim time to advance [s], 0 < seconds <= 60 (1 ms ticks)"
    )


# -- responses ------------------------------------------------------------------------------
class Pose(_Response):
    position: Vec3 = Field(description="position [m]")
    wxyz: list[float] = Field(description="orientation, unit quaternion (w, x, y, z)")


class ArmState(_Response):
    """One arm. Joint vectors have the arm's joint count (6 master, 7 slave; 1 with
    axes=yaw)."""

    q: list[float] = Field(description="joint angles [rad]")
    qd: list[float] = Field(description="joint rates [rad/s]")
    tau: list[float] = Field(description="applied (saturated) joint torques [N m]")
    wrist: Pose = Field(
        description="master: the grip in the operator's shoulder frame; slave: the wrist in "
        "the slave's shoulder frame [m]"
    )


class Forces(_Response):
    operator: list[float] = Field(
        description="F_o: wrench of the operator's hand on the master grip (F/T sensor, "
        "filtered), operator shoulder-frame axes, about the grip point: [N] x3, [N m] x3"
    )
    environment: list[float] = Field(
        description="F_e: wrench the slave applies to the environment, slave shoulder-frame "
        "axes, about the wrist point: [N] x3, [N m] x3; F_o = F_e in steady contact (eq 5)"
    )


class OperatorPose(_Response):
    position: Vec3 = Field(description="hand position [m], operator shoulder frame")
    wxyz: list[float] = Field(description="hand orientation, unit quaternion (w, x, y, z)")
    swivel: float = Field(description="elbow swivel angle [rad]")


class OperatorState(_Response):
    """The operator: the smoothed target the hand follows, the goal it was given, and the
    shoulder roll theta3 from the swivel-angle IK."""

    position: Vec3 = Field(description="smoothed target hand position [m], operator shoulder frame")
    wxyz: list[float] = Field(description="smoothed target orientation (w, x, y, z)")
    swivel: float = Field(description="smoothed elbow swivel angle [rad]")
    theta3: float | None = Field(
        description="operator's shoulder roll from the swivel IK [rad] (telesar scenario)"
    )
    goal: OperatorPose = Field(description="the last goal given (REST or viewer)")
    q: list[float] | None = Field(default=None, description="operator's arm joint angles from the IK [rad]")
    state: str = Field(
        description="operator watchdog: active; frozen (no input from the driver for the "
        "operator timeout: the target holds); damped (twice that: the master is damped too)"
    )


class Environment(_Response):
    wall: bool = Field(description="the wall is present")
    wall_x: float = Field(description="x [m] of the wall face, slave shoulder frame")
    forearm_weight: bool = Field(description="0.5 kg on the slave's forearm")
    partner: bool = Field(description="the handshake partner is present")


class Percentiles(_Response):
    p50: float = Field(description="median [ms]")
    p99: float = Field(description="99th percentile [ms]")
    max: float = Field(description="maximum [ms]")


class TickCost(_Response):
    mean: float = Field(description="mean compute time of a tick [ms]")
    p99: float = Field(description="99th percentile [ms]")


class RunnerStats(_Response):
    """Pacing figures of the session's runner. Tick d after an anchor is due at
    t0 + (d+1) ms; lateness = finish time - due time (negative: early)."""

    clock: Literal["realtime", "manual"] = Field(
        description="realtime: paced at 1 kHz; manual: stepped by POST .../step"
    )
    mode: str = Field(description="shared: one thread steps all sessions; per_session")
    paused: bool = Field(description="the clock is stopped")
    ticks: int = Field(description="ticks stepped since creation")
    overruns: int = Field(
        description="ticks that finished after their due time (total); a few per second under load are "
        "harmless: the runner catches up within the max lag, every tick is still 1 ms of sim time"
    )
    slipped_ticks: int = Field(
        description="ticks dropped to catch up after > max lag (total): the sim then stays that much behind "
        "the wall clock; any at all means the machine was too busy (fewer sessions, or TELESAR_MAX_LAG_S)"
    )
    window_ticks: int = Field(description="ticks in the lateness/cost window (<= 1000)")
    rtf: float | None = Field(
        description="real-time factor: sim time / wall time over the last ~2 s (manual: "
        "speed of the last step request)"
    )
    behind_ms: float | None = Field(description="how far the sim lags the wall clock now [ms]")
    lateness_ms: Percentiles | None = Field(
        description="tick lateness over the window [ms]; a few ms is fine for viewing and never changes the "
        "physics (each tick is 1 ms of sim time)"
    )
    tick_ms: TickCost | None = Field(description="tick compute time over the window [ms]")
    error: str | None = Field(description="why the runner paused the session (a tick raised)")
    worker: int | None = Field(default=None, description="index of the stepping worker (shared mode)")
    priority: str | None = Field(
        default=None,
        description='scheduling priority of the stepping thread, e.g. "SCHED_FIFO 10", "nice -10" '
        'or "normal (not permitted)"; null before it first ran or for a manual session',
    )
    late_ticks: dict[str, int] | None = Field(
        default=None,
        description="realtime: ticks that finished more than X ms late since creation, for X in "
        "0, 0.25, 0.5, 1, 1.5, 2, 3, 5, 10, 20, 50, 100 (keys); differences over a span give the "
        "exact share of its ticks within each bound",
    )
    core: Literal["c", "python"] | None = Field(
        default=None,
        description="where the worker's 1 kHz loop runs: c (the compiled engine's runner core, "
        "no GIL between Python events) or python (the reference runner, and every manual session)",
    )


class Explanation(_Response):
    """One reason the slave does not follow (`telesar.sim.explain`)."""

    kind: Literal["joint_limit", "torque_saturation", "reach", "wall", "speed_cap", "status"] = Field(
        description="joint_limit: a joint within 6 deg of its stop (at the safety layer's virtual wall); torque_saturation: applied torque at "
        "the motor limit; reach: the hand goal or the slave at the edge of its reach; wall: the slave "
        "presses on the wall; speed_cap: the hand target at its speed cap; status: e-stop, fault, "
        "operator watchdog or alignment"
    )
    message: str = Field(description="one sentence for people")
    side: str | None = Field(default=None, description="master, slave or operator")
    joint: str | None = Field(default=None, description="joint name (J1..J7, JT1..JT6)")
    end: str | None = Field(default=None, description="lower/upper (limit) or positive/negative (torque)")
    value: float | None = Field(default=None, description="the value now, in `unit`")
    limit: float | None = Field(default=None, description="the limit it meets, in `unit`")
    unit: str | None = Field(default=None, description="rad, N m, m, N or m/s")


class SessionState(_Response):
    """A consistent state of one session after a tick (see the module notes for frames)."""

    id: str = Field(description="session id")
    t: float = Field(description="sim time [s]")
    tick: int = Field(description="ticks of 1 ms since the last reset")
    status: str = Field(
        description="most severe first: estopped (e-stop, latched until reset), faulted (a "
        "watchdog tripped the safe stop: damping-only torques; reset to clear), paused (the "
        "clock is stopped), aligning (the slave walks to the master before tracking), running"
    )
    fault: str | None = Field(description="why the session faulted")
    paused: bool = Field(description="the clock is stopped")
    clock: Literal["realtime", "manual"] = Field(
        description="realtime: paced at 1 kHz; manual: stepped by POST .../step"
    )
    scenario: str = Field(description="telesar or dual_master")
    axes: str = Field(description="all, or yaw (dual_master shoulder yaw only)")
    law: str = Field(description="the law applied now")
    params: dict[str, list[float]] = Field(description="the parameters applied now (units: GET /api/laws)")
    master: ArmState = Field(description="master arm (dual_master: the right master)")
    slave: ArmState = Field(description="slave arm (dual_master: the left master as virtual slave)")
    forces: Forces = Field(description="F_o and F_e [N, N m]; frames and signs in the field descriptions")
    tracking_error: list[float] = Field(
        description="task error X_m - X_s: position [m] x3, rotation vector [rad] x3 (one "
        "entry [rad] with axes=yaw)"
    )
    operator: OperatorState = Field(description="the operator model (operator shoulder frame)")
    environment: Environment = Field(description="remote-site options in effect")
    saturated: bool = Field(description="a torque command hit a motor limit in the last tick")
    driver: str | None = Field(
        description="the client that holds the control lock and drives the operator, if any"
    )
    recording: str | None = Field(
        description="id of the recording in progress (GET /api/recordings/{id}), if any"
    )
    total_ticks: int = Field(description="ticks of 1 ms since creation (not reset)")
    runner: RunnerStats = Field(description="pacing figures of the session's runner")
    network: dict[str, Any] | None = Field(
        default=None,
        description="network settings, and per direction (to_slave, to_master) the delay applied "
        "this tick [ms], packets sent and lost (GET .../network)",
    )
    passivity: dict[str, Any] | None = Field(
        default=None, description="passivity tool and energy meters [J] (GET .../passivity)"
    )
    engine: str = Field(description="the tick's engine: compiled (C) or python (the reference)")
    explanations: list[Explanation] = Field(
        default_factory=list,
        description="why the slave does not follow, if anything holds it back (empty: nothing does)",
    )
    head: HeadState | None = Field(default=None, description="the robot head (telesar scenario), else null")


class SessionInfo(_Response):
    id: str = Field(description="session id")
    scenario: str = Field(description="telesar or dual_master")
    axes: str = Field(description="all, or yaw (dual_master shoulder yaw only)")
    clock: Literal["realtime", "manual"] = Field(
        description="realtime: paced at 1 kHz; manual: stepped by POST .../step"
    )
    seed: int = Field(description="seed of the sensor noise")
    law: str = Field(description="the law applied now")
    status: str = Field(description="running, aligning, paused, faulted or estopped")
    paused: bool = Field(description="the clock is stopped")
    t: float = Field(description="sim time [s]")
    rtf: float | None = Field(description="real-time factor: sim time / wall time over the last ~2 s")
    created: float = Field(description="creation time, Unix time [s]")
    default: bool = Field(description="the session created at start-up")
    viewer_url: str = Field(description="the 3D viewer of this session (relative URL)")
    stream_url: str = Field(description="WebSocket of state frames (relative URL, ?hz=1..60)")
    engine: str = Field(description="the tick's engine: compiled (C) or python (the reference)")


class ControlState(_Response):
    law: str = Field(description="the law requested last (applied at a tick boundary)")
    params: dict[str, list[float]] = Field(description=_PARAMS_DOC)


class ParamInfo(_Response):
    name: str = Field(description="parameter name")
    size: int = Field(description="6 (translation x y z, rotation x y z) or 1")
    default: list[float] = Field(description="default value(s), in `unit` / `unit_rotation`")
    unit: str = Field(description="SI unit of the translational entries (or the scalar)")
    unit_rotation: str | None = Field(description="SI unit of the rotational entries")
    min: float = Field(description="lower bound of translational entries (or the scalar)")
    max: float = Field(description="upper bound of translational entries (or the scalar)")
    min_rotation: float | None = Field(description="lower bound of rotational entries")
    max_rotation: float | None = Field(description="upper bound of rotational entries")
    min_exclusive: bool = Field(description="the lower bound is exclusive")
    description: str = Field(description="what the parameter does")


class LawInfo(_Response):
    name: str = Field(description="law name, as used in PUT .../control")
    title: str = Field(description="human-readable title")
    description: str = Field(description="what the law does (paper equations)")
    params: list[ParamInfo] = Field(description="the law's parameters")


class Telemetry(_Response):
    """The recent window, oldest first. `data[name]` is a list of rows (one number per row
    for 1-wide signals, else a list of `fields[name]` numbers). Signals use the units and
    frames of the state: t [s]; q_* [rad], qd_* [rad/s], tau_* [N m] (_m master, _s slave);
    x_m/x_s wrist pose (position [m], rotation vector [rad]); F_o, F_e (as in the state,
    [N, N m]); *_true the noiseless values; f_task_* the task-space external forces;
    error X_m - X_s; target the operator's smoothed target; swivel, theta3, phi_measured
    [rad]. Missing values (e.g. theta3 before the IK has run) are null."""

    hz: float = Field(description="row rate [Hz] after downsampling (1 kHz = every tick)")
    rows: int = Field(description="number of rows")
    fields: dict[str, int] = Field(description="signal name -> width")
    data: dict[str, list[Any]] = Field(description="signal name -> rows")


class ViewerStall(_Response):
    """A connected 3D viewer that has got no frame for a while (logged by the server)."""

    session: str = Field(description="session id")
    client: int | None = Field(
        description="viser client id, or null: the viewer's frame thread sends no frames at all"
    )
    silent_s: float = Field(description="time since the client's last frame, or since it connected [s]")
    pending_messages: int = Field(description="scene messages queued since the last one it was sent")


class CpuLayout(_Response):
    """The CPUs of the stepping workers' C loops and of every other thread
    (`telesar.sim.cpu_split`)."""

    layout: Literal["split", "shared"] = Field(
        description="split: the workers on their own CPUs; shared: every thread on every CPU"
    )
    worker_cpus: list[int] = Field(description="CPUs the workers' loops may run on")
    other_cpus: list[int] = Field(description="CPUs every other thread may run on")
    worker_load: float = Field(description="the workers' busy fraction of their CPUs over the last check")
    reason: str = Field(description="why this layout, e.g. 'split (worker load 46% of CPU [1])'")


class Worker(_Response):
    name: str | None = Field(description="the stepping worker's name")
    isolation: Literal["process", "thread"] = Field(
        description="process: its 1 kHz loop runs in a worker process of its own (a crash there "
        "faults only its sessions); thread: in a thread of the server (settings.runner_isolation)"
    )
    pid: int | None = Field(description="the worker process's id while it runs (process isolation)")
    isolation_reason: str | None = Field(
        description="why a worker process was asked for and a thread runs instead, if so"
    )
    sessions: int = Field(description="sessions it steps")
    priority: str | None = Field(description="scheduling priority granted to its loop")
    alive: bool = Field(description="its loop (and service thread) run")


class Health(_Response):
    status: Literal["ok"] = Field(description="ok while the server runs")
    version: str = Field(description="telesar version")
    sessions: int = Field(description="sessions held")
    uptime_s: float = Field(description="time since start-up [s]")
    viewer: bool = Field(description="3D viewers are available")
    runner_load: float = Field(description="fraction of wall time the runner thread(s) step")
    runner_errors: list[str] = Field(
        default_factory=list,
        description="why a stepping worker stopped, for each that did (its sessions are faulted)",
    )
    workers: list[Worker] = Field(default_factory=list, description="the stepping workers")
    loop_lag_ms: float = Field(
        description="worst lateness of the server's event loop over the last second [ms] (telesar.api.looplag)"
    )
    viewer_stalls: list[ViewerStall] = Field(
        default_factory=list,
        description="connected 3D viewers that get no frames (telesar.viz.liveness); empty when all do",
    )
    idle: str = Field(
        default="default (not requested)",
        description='what idle cores do while the runner runs: "poll (cpu_dma_latency 0 us)" or '
        '"default (...)" with the reason (settings.runner_idle_poll, telesar.sim.cpu_idle)',
    )
    cpus: CpuLayout | None = Field(
        default=None,
        description="where the stepping workers and the other threads run (settings.runner_cpus)",
    )


class LockInfo(_Response):
    """The control lock of a session."""

    session: str = Field(description="session id")
    holder: str | None = Field(description="the client that drives, or null: anyone may write")
    kind: Literal["rest", "stream", "viewer"] | None = Field(
        description="rest: taken by POST .../lock; stream: by a state-stream client's operator message; "
        "viewer: by a 3D viewer's Take control"
    )
    since: float | None = Field(description="when it was taken, Unix time [s]")
    expires_in: float | None = Field(
        description="a REST lease ends after this long without a write from its holder [s]"
    )


class LockGrant(LockInfo):
    lease: str = Field(
        description="the lease: send it as X-Telesar-Lease on writes, or send X-Telesar-Client"
    )


class RecordingInfo(_Response):
    id: str = Field(description="recording id")
    session: str = Field(description="the session recorded")
    state: Literal["recording", "complete", "interrupted"] = Field(
        description="recording: in progress; complete: stopped and closed; interrupted: the "
        "server stopped without closing it (readable up to its last flush)"
    )
    bytes: int = Field(description="size of the MCAP file [bytes]")
    started: float = Field(description="start, Unix time [s]")
    ended: float | None = Field(description="end, Unix time [s] (null while in progress)")
    messages: int | None = Field(description="MCAP messages written (null until stopped)")
    seconds: float | None = Field(
        default=None, description="sim time recorded [s] (so far, while in progress)"
    )
    law: str | None = Field(default=None, description="the control law when recording started")
    scenario: str | None = Field(default=None, description="the session's scenario")
    note: str | None = Field(
        default=None,
        description="why the recording stopped when it was not asked to (a length or size limit)",
    )
    url: str = Field(description="download URL of the MCAP file (relative)")


class ErrorItem(BaseModel):
    type: str
    loc: list[str | int]
    msg: str


class ValidationErrorBody(BaseModel):
    detail: list[ErrorItem]


class ErrorBody(BaseModel):
    detail: str


class LockConflict(BaseModel):
    detail: str
    holder: str | None = Field(
        default=None,
        description="the client that holds the control lock (null: the conflict is with the session state)",
    )


class ExperimentSeries(BaseModel):
    t: list[float] = Field(description="sim time [s]")
    units: dict[str, str] = Field(description="unit of each signal")
    signals: dict[str, list[float | None]] = Field(description="signal name -> values at t")


class ExperimentResult(BaseModel):
    """One experiment's outcome (`telesar.experiments.result.ExperimentResult`)."""

    experiment: str = Field(description="E1..E5")
    title: str
    source: str = Field(description="where the paper reports it, e.g. 'Fig. 20'")
    laws: list[str] = Field(description="the laws `metrics` is grouped by (empty: not per law)")
    metrics: dict[str, Any] = Field(
        description="{law: {name: value}} or {name: value}; a value is a number or {axis: number}"
    )
    units: dict[str, str] = Field(description="unit of every metric name ('1': dimensionless)")
    paper: dict[str, Any] = Field(description="the paper's values under the key paths of `metrics`")
    paper_notes: dict[str, str] = Field(description="what the paper says about a law as a whole")
    ranking: dict[str, str] = Field(description="best / worst law per criterion (may be empty)")
    protocol: str = Field(description="the scripted operator motion and the metric definitions")
    series: dict[str, ExperimentSeries] = Field(description="per law: its time series")


# -- network and passivity (issue 10; routes in telesar.api.routes.network) --------------------
class LinkUpdate(_Request):
    """One direction's settings; omitted fields keep their value."""

    delay_ms: float | None = Field(default=None, description="fixed one-way delay, 0..1000 ms")
    jitter_ms: float | None = Field(
        default=None, description="mean (= standard deviation) of the exponential extra delay, 0..100 ms"
    )
    loss: float | None = Field(default=None, description="packet loss probability (good state), 0..1")
    rate_hz: float | None = Field(default=None, description="send rate, 1..1000 Hz (hold-last-sample)")
    burst_enter: float | None = Field(default=None, description="P(good -> bad) per tick, 0..1")
    burst_exit: float | None = Field(default=None, description="P(bad -> good) per tick, 0 < p <= 1")
    burst_loss: float | None = Field(
        default=None, description="packet loss probability in the bad state, 0..1"
    )


class NetworkUpdate(LinkUpdate):
    """Top-level fields: both directions; `to_slave` / `to_master`: one (applied after)."""

    to_slave: LinkUpdate | None = Field(default=None, description="master -> slave only")
    to_master: LinkUpdate | None = Field(default=None, description="slave -> master only")


class PassivityUpdate(_Request):
    tool: str | None = Field(
        default=None, description="none, meter, tdpa or wave (wave: force_feedback only)"
    )
    wave_b: float | None = Field(default=None, description="wave impedance b, 0.1..2000 N s/m")
