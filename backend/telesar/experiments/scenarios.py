"""Experiments E1-E5 of section 4.3, as scripted headless runs.

The paper does not give the operator's motion; ours is scripted here (slow, gesture-like,
minimum-jerk or sinusoidal hand motions) and documented in each result's `protocol`.
All laws run with their defaults: the impedance law with the paper's M = 6 kg,
B = 19.6 N s/m, K = 19.6 N/m, the position servos of the other two laws with the same
stiffness and damping (Kp = K, Kv = B), so the comparison is of the control structures.
Forces are the F/T sensors' (filtered) readings; F_e is the force the slave applies to
the environment (see telesar.sim.snapshot). Each returns an `ExperimentResult`; the
registry (`telesar.experiments.registry`) lists them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from telesar.control.task import ArcTask
from telesar.experiments.base import norm3, rms, run_scripted, sample, series, window
from telesar.experiments.motion import HandSample, min_jerk, rotate_about_z, waypoints
from telesar.experiments.result import ExperimentResult, Series
from telesar.sim.config import Environment, SessionConfig
from telesar.sim.session import Session

Array = np.ndarray
LAWS3 = ("symmetric", "force_feedback", "impedance")
#: Units of the wall-tracing metrics (E2, E5).
TRACE_UNITS = {
    "operational_force_rms_N": "N",
    "wall_force_rms_N": "N",
    "force_tracking_rms_N": "N",
    "contact_fraction": "1",
}


def _home(scenario: str, axes: str = "all") -> Session:
    """A session at home, read for poses only (never stepped: no telemetry history)."""
    return Session(
        SessionConfig(
            scenario=scenario, axes=axes, environment=Environment(wall=False), telemetry_seconds=0.001
        )
    )


def _r(x: float, n: int = 4) -> float:
    return float(round(x, n))


# -- E1 --------------------------------------------------------------------------------------
E1_AMPLITUDE = 0.25  # [rad] shoulder-yaw swing of the hand
E1_FREQUENCY = 0.15  # [Hz]
E1_FREE = 8.0  # [s] free-motion phase
E1_PUSH = 0.6  # [rad] the hand's yaw target in the contact phase (beyond the wall)
E1_WALL_X = 0.30  # [m] wall face in the virtual slave's task frame
E1_HOLD = 8.0  # [s] contact phase; the last 3 s are measured


def e1() -> ExperimentResult:
    """Single shoulder-yaw axis, right master drives left master (Figs. 17-19, Table 6)."""
    ref = _home("dual_master", "yaw")
    p0, R0 = ref.rig.master.binding.wrist_pose()
    axis = ref.rig.master.model.frame_pose(ref.rig.master.home_q, "master_link1")[0]
    task = ref.rig.master.task
    assert isinstance(task, ArcTask)
    r = float(task.gain)
    w = 2 * np.pi * E1_FREQUENCY

    def angle(t: float) -> tuple[float, float]:
        if t < E1_FREE:
            return E1_AMPLITUDE * np.sin(w * t), E1_AMPLITUDE * w * np.cos(w * t)
        s, ds = min_jerk(t, E1_FREE + 0.5, 1.5)
        return E1_PUSH * s, E1_PUSH * ds

    traj = sample(rotate_about_z(p0, R0, axis, angle), E1_FREE + E1_HOLD)  # the same for each law
    metrics: dict[str, Any] = {}
    plots: dict[str, Series] = {}
    for law in LAWS3:
        _, tel = run_scripted(
            SessionConfig(scenario="dual_master", axes="yaw", law=law, environment=Environment(wall=False)),
            traj,
            E1_FREE + E1_HOLD,
            [(E1_FREE, lambda s: s.set_environment(wall=True, wall_x=E1_WALL_X))],
        )
        free = window(tel, 1.0, E1_FREE)
        contact = window(tel, E1_FREE + E1_HOLD - 3.0, E1_FREE + E1_HOLD)
        err = (tel["x_task_m"][:, 0] - tel["x_task_s"][:, 0]) / r  # [rad] of shoulder yaw
        f_o, f_e = tel["f_task_m"][:, 0], -tel["f_task_s"][:, 0]  # tangential [N]
        metrics[law] = {
            "following_rms_error": _r(rms(err[free]), 5),
            "operational_force_peak_N": _r(float(np.max(np.abs(f_o[free])))),
            "force_presentation_error": _r(
                float(np.mean(np.abs(f_o[contact] - f_e[contact])) / np.mean(np.abs(f_e[contact])))
            ),
            "contact_F_o_N": _r(float(np.mean(f_o[contact]))),
            "contact_F_e_N": _r(float(np.mean(f_e[contact]))),
        }
        plots[law] = series(
            tel,
            {
                "F_o": ("N", lambda d: d["f_task_m"][:, 0]),
                "F_e": ("N", lambda d: -d["f_task_s"][:, 0]),
                "yaw_error": ("rad", lambda d: (d["x_task_m"][:, 0] - d["x_task_s"][:, 0]) / r),
            },
            hz=25,
        )
    ranking = {
        "following_best": min(LAWS3, key=lambda k: metrics[k]["following_rms_error"]),
        "operational_force_worst": max(LAWS3, key=lambda k: metrics[k]["operational_force_peak_N"]),
        "force_presentation_worst": max(LAWS3, key=lambda k: metrics[k]["force_presentation_error"]),
    }
    table_6 = {  # the paper's grades: following, operational force, force presentation
        "symmetric": ("Moderate", "Bad", "Good"),
        "force_feedback": ("Moderate", "Good", "Bad"),
        "impedance": ("Good", "Good", "Good"),
    }
    graded = ("following_rms_error", "operational_force_peak_N", "force_presentation_error")
    return ExperimentResult(
        experiment="E1",
        title="Single shoulder-yaw axis, right master drives left master",
        source="Figs. 17-19, Table 6",
        laws=LAWS3,
        metrics=metrics,
        units={
            "following_rms_error": "rad",
            "operational_force_peak_N": "N",
            "force_presentation_error": "1",
            "contact_F_o_N": "N",
            "contact_F_e_N": "N",
        },
        paper={
            **{law: dict(zip(graded, grades, strict=True)) for law, grades in table_6.items()},
            "ranking": {
                "following_best": "impedance",
                "operational_force_worst": "symmetric",
                "force_presentation_worst": "force_feedback",
            },
        },
        ranking=ranking,
        protocol=(
            f"dual_master scenario, all joints but the shoulder yaw locked; task = grip arc length about the yaw "
            f"axis (r = {r:.3f} m). Free motion: the hand swings {E1_AMPLITUDE} rad at {E1_FREQUENCY} Hz for "
            f"{E1_FREE:g} s (metrics over 1-{E1_FREE:g} s); then a wall at x = {E1_WALL_X} m blocks the virtual "
            f"slave and the hand pushes to {E1_PUSH} rad; force presentation = mean|F_o - F_e| / mean|F_e| over "
            f"the last 3 s. following_rms_error in rad of shoulder yaw; forces tangential [N]."
        ),
        series=plots,
    )


# -- E2 / E5: tracing a wall ------------------------------------------------------------------
def _trace(
    scenario: str,
    wall_x: float,
    push: float,
    sweep: float,
    laws: tuple[str, ...],
    name: str,
    title: str,
    source: str,
    paper_notes: dict[str, str],
) -> ExperimentResult:
    ref = _home(scenario)
    p0, R0 = ref.rig.master.binding.wrist_pose()
    press = p0 + np.array([push, 0.0, 0.0])
    moves = [
        (0.5, 2.0, press),
        (3.0, 3.0, press + np.array([0.0, sweep, 0.0])),
        (6.5, 4.0, press - np.array([0.0, sweep, 0.0])),
        (11.0, 3.0, press),
    ]
    duration = 14.5
    traj = sample(waypoints(p0, R0, moves, swivel=ref.operator.swivel), duration)  # the same for each law
    metrics: dict[str, Any] = {}
    plots: dict[str, Series] = {}
    for law in laws:
        _, tel = run_scripted(
            SessionConfig(scenario=scenario, law=law, environment=Environment(wall=True, wall_x=wall_x)),
            traj,
            duration,
        )
        fe = norm3(tel["F_e"])
        contact = window(tel, 3.0, duration) & (fe > 0.2)
        fo = norm3(tel["F_o"])
        diff = np.linalg.norm(tel["F_o"][:, :3] - tel["F_e"][:, :3], axis=1)
        metrics[law] = {
            "operational_force_rms_N": _r(rms(fo[contact])),
            "wall_force_rms_N": _r(rms(fe[contact])),
            "force_tracking_rms_N": _r(rms(diff[contact])),
            "contact_fraction": _r(float(np.mean(contact[window(tel, 3.0, duration)]))),
        }
        plots[law] = series(
            tel,
            {
                "F_o": ("N", lambda d: norm3(d["F_o"])),
                "F_e": ("N", lambda d: norm3(d["F_e"])),
                "F_o_x": ("N", lambda d: d["F_o"][:, 0]),
                "F_e_x": ("N", lambda d: d["F_e"][:, 0]),
            },
            hz=25,
        )
    return ExperimentResult(
        experiment=name,
        title=title,
        source=source,
        laws=laws,
        metrics=metrics,
        units=TRACE_UNITS,
        paper_notes=paper_notes,
        protocol=(
            f"{scenario} scenario, wall face at x = {wall_x} m. The hand pushes {push} m forward from home (0.5-2.5 s), "
            f"then sweeps +-{sweep} m along y (3-14 s, minimum-jerk). Metrics over t >= 3 s while |F_e| > 0.2 N: "
            "RMS of |F_o|, |F_e| and |F_o - F_e| (force vectors, N); contact_fraction = the share of "
            "t >= 3 s in contact."
        ),
        series=plots,
    )


def e2() -> ExperimentResult:
    """All six axes of both masters; the virtual slave traces a wall (Fig. 20)."""
    return _trace(
        "dual_master",
        0.30,
        0.12,
        0.06,
        LAWS3,
        "E2",
        "All six axes of both masters; the virtual slave traces a wall",
        "Fig. 20",
        {
            "symmetric": "operational force large: the operation itself requires large force",
            "force_feedback": "the virtual slave pushes the wall with superfluous force the operator cannot feel",
            "impedance": "tracing with stable force",
        },
    )


def e5() -> ExperimentResult:
    """The 7-DOF slave traces a wall (Fig. 23)."""
    return _trace(
        "telesar",
        0.47,
        0.12,
        0.06,
        LAWS3,
        "E5",
        "The 7-DOF slave traces a wall",
        "Fig. 23",
        {
            "impedance": "small operational force; master and slave forces comparatively close; stable trace",
        },
    )


# -- E3 ---------------------------------------------------------------------------------------
def e3() -> ExperimentResult:
    """0.5 kg on the virtual slave's forearm: operational force without and with it (Fig. 21)."""
    ref = _home("dual_master")
    p0, R0 = ref.rig.master.binding.wrist_pose()
    f, ax, az = 0.25, 0.05, 0.07
    w = 2 * np.pi * f

    def traj(t: float) -> HandSample:
        p = p0 + np.array([ax * np.sin(w * t), 0.0, az * (1 - np.cos(w * t))])
        v = np.array([ax * w * np.cos(w * t), 0.0, az * w * np.sin(w * t)])
        return HandSample(p, R0, v, np.zeros(3))

    duration = 9.0
    rows = sample(traj, duration)  # the same for each run
    laws = ("symmetric", "impedance")
    metrics: dict[str, Any] = {}
    plots: dict[str, Series] = {}
    for law in laws:
        out = {}
        runs: list[Series] = []
        for weight in (False, True):
            _, tel = run_scripted(
                SessionConfig(
                    scenario="dual_master",
                    law=law,
                    environment=Environment(wall=False, forearm_weight=weight),
                ),
                rows,
                duration,
            )
            fo = norm3(tel["F_o"])[window(tel, 1.0, duration)]
            out["with_weight_N" if weight else "without_weight_N"] = _r(float(np.max(fo)))
            name = "F_o_with_weight" if weight else "F_o_without_weight"
            runs.append(series(tel, {name: ("N", lambda d: norm3(d["F_o"]))}, hz=25))
        out["increase_N"] = _r(out["with_weight_N"] - out["without_weight_N"])
        metrics[law] = out
        # Both runs sample the same times: one series per law with both.
        plots[law] = Series(
            runs[0].t, {**runs[0].signals, **runs[1].signals}, {**runs[0].units, **runs[1].units}
        )
    return ExperimentResult(
        experiment="E3",
        title="0.5 kg on the virtual slave's forearm: operational force without and with it",
        source="Fig. 21",
        laws=laws,
        metrics=metrics,
        units={"without_weight_N": "N", "with_weight_N": "N", "increase_N": "N"},
        paper={
            "symmetric": {"without_weight_N": 7.4, "with_weight_N": 9.3, "increase_N": 1.9},
            "impedance": {"without_weight_N": 3.7, "with_weight_N": 3.9, "increase_N": 0.2},
        },
        protocol=(
            f"dual_master scenario, no wall. The hand moves in the x-z plane: x = {ax} sin(wt), z = {az} (1 - cos wt), "
            f"f = {f} Hz, for {duration:g} s, without and with 0.5 kg on the virtual slave's forearm (in the controllers' "
            "model too). Metric: peak |F_o| (force-vector norm, N) over 1-9 s, the same definition for both."
        ),
        series=plots,
    )


# -- E4 ---------------------------------------------------------------------------------------
def e4() -> ExperimentResult:
    """The 7-DOF slave in free space: maximum wrist overshoot per axis (Table 7)."""
    ref = _home("telesar")
    p0, R0 = ref.rig.master.binding.wrist_pose()
    d = 0.10
    moves: list[tuple[float, float, Array]] = []
    t = 0.5
    hold = 3.0
    plan = []
    for k in range(3):
        for sign in (1.0, -1.0):
            target = p0 + (sign * d if sign > 0 else 0.0) * np.eye(3)[k]
            moves.append((t, 1.0, target))
            plan.append((k, t, t + 1.0 + hold, target, sign))
            t += 1.0 + hold
    traj = waypoints(p0, R0, moves, swivel=ref.operator.swivel)
    _, tel = run_scripted(SessionConfig(scenario="telesar", environment=Environment(wall=False)), traj, t)
    xs = tel["x_s"][:, :3]
    xm = tel["x_m"][:, :3]
    over = np.zeros(3)
    for k, t0, t1, _target, sign in plan:
        sel = window(tel, t0, t1)
        direction = sign  # direction of this move along axis k
        final = np.mean(xm[window(tel, t1 - 0.5, t1), k])
        over[k] = max(over[k], float(np.max(direction * (xs[sel, k] - final))))
    err = np.linalg.norm(xm - xs, axis=1)
    return ExperimentResult(
        experiment="E4",
        title="The 7-DOF slave in free space: maximum wrist overshoot per axis (impedance law)",
        source="Table 7",
        metrics={
            "max_overshoot_mm": {ax: _r(1000 * max(o, 0.0), 2) for ax, o in zip("xyz", over, strict=True)},
            "following_rms_error_mm": _r(1000 * rms(err), 2),
        },
        units={"max_overshoot_mm": "mm", "following_rms_error_mm": "mm"},
        paper={"max_overshoot_mm": {"x": 11.6, "y": 21.9, "z": 26.8}},
        protocol=(
            f"telesar scenario (7-DOF slave, modified impedance law, paper defaults), free space. The hand makes "
            f"{d} m minimum-jerk moves (1 s) out and back along x, y and z, holding {hold:g} s after each. Overshoot of a "
            "move = how far the slave wrist goes past the master's final position along the move's axis; the table "
            "gives the maximum per axis [mm]."
        ),
        series={
            "impedance": series(
                tel,
                {
                    "slave_x": ("m", lambda d: d["x_s"][:, 0]),
                    "slave_y": ("m", lambda d: d["x_s"][:, 1]),
                    "slave_z": ("m", lambda d: d["x_s"][:, 2]),
                    "master_x": ("m", lambda d: d["x_m"][:, 0]),
                    "master_y": ("m", lambda d: d["x_m"][:, 1]),
                    "master_z": ("m", lambda d: d["x_m"][:, 2]),
                },
                hz=25,
            )
        },
    )
