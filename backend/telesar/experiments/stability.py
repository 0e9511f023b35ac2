"""Contact under delay on the one-axis rig of E1: one run (`contact_run`) and its metrics.

Why the one-axis rig: delay-induced instability of a contact is a property of the loop
along the contact normal; the shoulder-yaw rig of E1 (dual_master, every joint but the
yaw locked, task = the grip's arc length [m]) has exactly that loop, with the real laws,
sensors, F/T filter and MuJoCo contact, at half the cost of a 6-axis tick.

The task (a short E2): the virtual slave starts 2.4 cm (arc) clear of a wall; the hand turns
the master's yaw by PUSH rad, 9 mm (arc) beyond the wall face, with a minimum-jerk move over
1 s from t = 0.2 s, and holds there until DURATION: a light, steady contact. Walls: MuJoCo contact with solref time constant
`WALLS[name]` (damping ratio 1): "soft", "paper" (the model's wall, as used by E1), "stiff".

Stable = the run did not trip a watchdog, and
- energy bounded: over the last TAIL s (the hand still, the contact made even at 400 ms) the
  network generated less than ENERGY_TOL J more, and
- no sustained oscillation: after the hand stopped (t >= 1.2 s) neither arm's arc velocity
  (20 ms central difference, so encoder steps do not count) reverses direction
  MAX_REVERSALS times (3 cycles) between excursions beyond +-OSC_BAND m/s (against a stiff
  wall the slave is pinned and the master shows the oscillation), and the slave's RMS arc
  velocity over the last TAIL s is below OSC_TOL m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from telesar.control.base import DT
from telesar.control.task import ArcTask
from telesar.experiments.motion import min_jerk, rotate_about_z
from telesar.experiments.result import ExperimentResult
from telesar.sim.session import Environment, Session, SessionConfig

Array = np.ndarray

#: Wall contact time constants [s] (MuJoCo solref[0]; 0.002 s is MuJoCo's stiffest at 1 ms).
WALLS = {"soft": 0.05, "paper": 0.01, "stiff": 0.002}
WALL_X = 0.30  # [m] wall face, virtual slave's task frame (E1's)
PUSH = 0.1  # [rad] the hand's yaw target (the wall face is at 0.073 rad)
DURATION = 3.5  # [s]
TAIL = 1.0  # [s] the last part of the run the energy and rest criteria look at
ENERGY_TOL = 1e-2  # [J] energy the network may generate over the tail
OSC_TOL = 5e-3  # [m/s] RMS slave arc velocity allowed over the tail
OSC_BAND = 5e-3  # [m/s] velocity excursions counted as motion
MAX_REVERSALS = 6
#: Servo gains at which the symmetric law oscillates against the stiff wall at 100 ms round
#: trip without TDPA (found with this rig; the paper's Kp = 19.6 N/m does not).
HIGH_GAIN = {"Kp": [3000.0, 19.6, 19.6, 0.196, 0.196, 0.196], "Kv": [2.0, 19.6, 19.6, 0.196, 0.196, 0.196]}


@dataclass(frozen=True)
class RunSpec:
    """One contact run. `params` override the law's defaults; `delay_ms` is the round
    trip (half each way); network extras (jitter_ms, loss, ...) apply to both directions."""

    law: str
    tool: str = "none"
    delay_ms: float = 0.0
    wall: str = "paper"
    params: dict[str, Any] = field(default_factory=dict)
    network: dict[str, Any] = field(default_factory=dict)
    wave_b: float = 20.0
    duration: float = DURATION
    seed: int = 0

    def key(self) -> dict[str, Any]:
        return {
            "law": self.law,
            "tool": self.tool,
            "delay_ms": self.delay_ms,
            "wall": self.wall,
            "params": self.params,
            "network": self.network,
            "wave_b": self.wave_b,
        }


def _velocity(x: Array) -> Array:
    """20 ms central difference [m/s] (0 at the ends)."""
    v = np.zeros(len(x))
    if len(x) > 20:
        v[10:-10] = (x[20:] - x[:-20]) / (20 * DT)
    return v


def reversals(v: Array, band: float) -> int:
    """How often v changes sign between excursions beyond +-band."""
    sign = np.sign(v[np.abs(v) > band])
    return int(np.count_nonzero(sign[1:] != sign[:-1])) if sign.size > 1 else 0


def _config(spec: RunSpec) -> SessionConfig:
    net = {"delay_ms": spec.delay_ms / 2.0, **spec.network}
    return SessionConfig(
        scenario="dual_master",
        axes="yaw",
        law=spec.law,
        params=spec.params or None,
        seed=spec.seed,
        environment=Environment(wall=True, wall_x=WALL_X),
        network=net,
        # "none" still meters (the meters only observe): energy_generated_J is reported.
        passivity={"tool": "meter" if spec.tool == "none" else spec.tool, "wave_b": spec.wave_b},
        telemetry_seconds=spec.duration + 0.01,
    )


def contact_run(spec: RunSpec) -> dict[str, Any]:
    """Run one contact task; metrics (forces tangential [N], F_e the slave's on the wall)."""
    if spec.wall not in WALLS:
        raise ValueError(f"wall {spec.wall!r}: one of {', '.join(WALLS)}")
    s = Session(_config(spec))
    rig = s.rig
    m = rig.remote.model
    m.geom_solref[rig.wall_geom] = (WALLS[spec.wall], 1.0)
    task = rig.master.task
    if not isinstance(task, ArcTask):  # pragma: no cover - the yaw rig has an arc task
        raise TypeError("the yaw rig's task is an arc")
    p0, R0 = rig.master.binding.wrist_pose()
    axis = rig.master.model.frame_pose(rig.master.home_q, "master_link1")[0]

    def angle(t: float) -> tuple[float, float]:
        u, du = min_jerk(t, 0.2, 1.0)
        return PUSH * u, PUSH * du

    traj = rotate_about_z(p0, R0, axis, angle)
    n = round(spec.duration / DT)
    e_gen = np.zeros(n)
    faulted: str | None = None
    for k in range(n):
        h = traj(k * DT)
        s.operator.set_target(h.p, h.R, h.v, h.w, h.swivel)
        s.step(1)
        e_gen[k] = s.passivity.meter.generated
        if s.status == "faulted":
            faulted = s.fault
            e_gen[k:] = e_gen[k]
            break
    tel = s.telemetry.window()
    en = s.energy_telemetry.window()
    rows = len(tel["t"])
    f_o, f_e = tel["f_task_m"][:, 0], -tel["f_task_s"][:, 0]
    err = tel["x_task_m"][:, 0] - tel["x_task_s"][:, 0]
    vs = tel["x_task_s"][:, 0]
    vel, vel_m = _velocity(vs), _velocity(tel["x_task_m"][:, 0])
    tail = min(round(TAIL / DT), n - 1)
    contact = np.arange(rows) * DT >= 1.2
    growth = float(e_gen[-1] - e_gen[-tail - 1])
    osc = float(np.sqrt(np.mean(vel[-tail:] ** 2))) if rows > tail else math.inf
    flips = max(reversals(vel[contact], OSC_BAND), reversals(vel_m[contact], OSC_BAND))
    stable = faulted is None and growth < ENERGY_TOL and osc < OSC_TOL and flips < MAX_REVERSALS
    fe_c = f_e[contact] if contact.any() else f_e
    fo_c = f_o[contact] if contact.any() else f_o
    w_m, w_s = en["W_m"][:, 0], en["W_s"][:, 0]
    return {
        **spec.key(),
        "stable": bool(stable),
        "faulted": faulted,
        "peak_force_N": float(np.max(np.abs(f_e))) if rows else math.nan,
        "rms_force_N": float(np.sqrt(np.mean(fe_c**2))) if rows else math.nan,
        "peak_operator_force_N": float(np.max(np.abs(f_o))) if rows else math.nan,
        "force_presentation_rms_N": float(np.sqrt(np.mean((fo_c - fe_c) ** 2))) if rows else math.nan,
        "tracking_rms_m": float(np.sqrt(np.mean(err**2))) if rows else math.nan,
        "energy_generated_J": float(e_gen[-1]),
        "energy_generated_tail_J": growth,
        "velocity_rms_tail_m_s": osc,
        "reversals": flips,
        "observer_min_J": float(min(np.min(w_m), np.min(w_s))) if rows else math.nan,
        "delay_applied_ms": float(np.mean(en["delay_to_slave_ms"][:, 0] + en["delay_to_master_ms"][:, 0])),
        "packets_lost": int(en["lost_to_slave"][-1, 0] + en["lost_to_master"][-1, 0]) if rows else 0,
    }


# -- E7: the stability map ------------------------------------------------------------------------
#: Round-trip delays [ms] of the map.
DELAYS_MS = (0, 10, 50, 100, 200, 400)
#: The map's laws: the three of the paper at their defaults, and the symmetric law at the
#: gains that oscillate against the stiff wall at 100 ms (HIGH_GAIN).
E7_LAWS: dict[str, tuple[str, dict[str, Any]]] = {
    "symmetric": ("symmetric", {}),
    "force_feedback": ("force_feedback", {}),
    "impedance": ("impedance", {}),
    "symmetric_high_gain": ("symmetric", HIGH_GAIN),
}


def tools_for(law: str) -> tuple[str, ...]:
    """The tools a law is mapped with: wave variables only for the position-force law."""
    from telesar.control.passivity import POSITION_FORCE

    return ("none", "tdpa", "wave") if law in POSITION_FORCE else ("none", "tdpa")


def e7_specs() -> list[tuple[str, RunSpec]]:
    out = []
    for name, (law, params) in E7_LAWS.items():
        for tool in tools_for(law):
            for d in DELAYS_MS:
                for wall in WALLS:
                    out.append(
                        (name, RunSpec(law=law, tool=tool, delay_ms=float(d), wall=wall, params=params))
                    )
    return out


def run_many(specs: list[RunSpec], workers: int | None = None) -> list[dict[str, Any]]:
    """Run specs on local processes (in order of the input)."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    n = workers or min(len(specs), os.cpu_count() or 1)
    if n <= 1 or len(specs) <= 1:
        return [contact_run(s) for s in specs]
    with ProcessPoolExecutor(n) as ex:
        return list(ex.map(contact_run, specs, chunksize=max(1, len(specs) // (4 * n))))


def e7() -> ExperimentResult:
    """The stability map: laws x tools x round-trip delay x wall on the one-axis rig."""
    labelled = e7_specs()
    results = run_many([s for _, s in labelled])
    metrics: dict[str, Any] = {}
    for (name, spec), r in zip(labelled, results, strict=True):
        cell = metrics.setdefault(name, {}).setdefault(spec.tool, {}).setdefault(str(int(spec.delay_ms)), {})
        cell[spec.wall] = {
            "stable": r["stable"],
            "peak_force_N": round(r["peak_force_N"], 3),
            "rms_force_N": round(r["rms_force_N"], 3),
            "tracking_rms_m": round(r["tracking_rms_m"], 5),
            "energy_generated_J": round(r["energy_generated_J"], 5),
        }
    return ExperimentResult(
        experiment="E7",
        title="stability map under delay: laws x passivity tools x round-trip delay x wall",
        source="ref. [18] (the impedance type applied to a system with time delay)",
        metrics=metrics,
        units={
            **{tool: "metrics[law][tool][delay_ms][wall]" for tool in ("none", "tdpa", "wave")},
            "stable": "1",
            "peak_force_N": "N",
            "rms_force_N": "N",
            "tracking_rms_m": "m",
            "energy_generated_J": "J",
        },
        laws=tuple(metrics),
        paper_notes={
            "impedance": (
                "ref. [18], Tachi and Sakaki 1990, 'Impedance controlled master slave manipulation system, "
                "Part I: basic concept and application to the system with time delay': the impedance type "
                "applied to a master-slave system with time delay"
            )
        },
        protocol=(
            "one-axis rig of E1 (shoulder yaw, task = grip arc [m]); the hand turns the master 0.1 rad "
            f"(9 mm arc past the wall face) in 1 s and holds; {DURATION:g} s runs; round-trip delay split evenly "
            "between the directions; walls: MuJoCo contact time constants "
            + ", ".join(f"{k} {v * 1000:g} ms" for k, v in WALLS.items())
            + f". Stable: no watchdog trip; over the last {TAIL:g} s the network generates < {ENERGY_TOL} J and the "
            f"slave's arc velocity RMS < {OSC_TOL * 1000:g} mm/s; after the hand stops neither arm's velocity "
            f"reverses {MAX_REVERSALS} times or more between excursions beyond {OSC_BAND * 1000:g} mm/s. "
            f"symmetric_high_gain: Kp = {HIGH_GAIN['Kp'][0]:g} N/m, Kv = {HIGH_GAIN['Kv'][0]:g} N s/m. Forces: F_e "
            "tangential [N] (peak over the run, RMS after 1.2 s); energy_generated_J: the largest energy the network "
            "(channel + coupling) gave out beyond what it received."
        ),
    )


def format_map(result: dict[str, Any]) -> str:
    """E7's map as text: per law and tool, one row per round-trip delay, per wall S (stable)
    or U (unstable) with the peak force [N] and the energy the network generated [J]."""
    lines = [
        "E7: stability map (S stable / U unstable; peak F_e [N]; energy generated by the network [J])",
        f"{'law':<20} {'tool':<5} {'RTT ms':>6}  " + "  ".join(f"{w:<22}" for w in WALLS),
    ]
    for law, tools in result["metrics"].items():
        for tool, by_delay in tools.items():
            for d, by_wall in by_delay.items():
                cells = "  ".join(
                    f"{'S' if c['stable'] else 'U'} {c['peak_force_N']:8.2f} N {c['energy_generated_J']:7.3f} J"
                    for c in (by_wall[w] for w in WALLS)
                )
                lines.append(f"{law:<20} {tool:<5} {d:>6}  {cells}")
    lines += ["", "protocol: " + result.get("protocol", "")]
    return "\n".join(lines)
