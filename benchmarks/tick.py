"""Tick benchmark: the compiled tick, the Python reference tick and the physics floor.

One tick of `Session` (telesar scenario: 6-DOF master and 7-DOF slave in two MuJoCo worlds,
impedance law, F/T sensors, encoders, elbow accelerometer and swivel IK, channel, operator
hand, safety layer and watchdogs, telemetry) is timed while a scripted operator moves the
arms: a slow Lissajous of the hand with a wrist wobble and a swivel sway, sent as an
operator goal every 50 ticks (a 20 Hz gizmo); only `Session.step(50)` is timed.

- `tick_us`: the compiled engine (engine="compiled"), per tick, in batches of 50 ticks.
- `python_tick_us`: the Python reference tick (engine="python"), same drive.
- `physics_us`: the two worlds' `mj_step` calls alone, replayed in C on scratch copies of
  the live worlds (refreshed from them every 100 steps, untimed), in the same run.
- `step1_us`: one `Session.step(1)` of the compiled engine, a call per tick (what a
  per-millisecond caller pays, Python's batch boundary included).
- `realtime_factor` = 1000 us / tick_us (on one core).

Batches of the three alternate; each figure is the median over batches of the batch mean.
Times are this thread's CPU time (`time.thread_time`, the cost of the work, which a busy
machine does not inflate by descheduling the benchmark); `--wall` times wall-clock instead.

    python benchmarks/tick.py            # readable table
    python benchmarks/tick.py --json     # one JSON object (first row's figures at top level)
"""

from __future__ import annotations

import argparse
import ctypes
import datetime as dt
import json
import math
import os
import platform
import statistics
import time
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin

from telesar.engine import load
from telesar.sim.config import SessionConfig
from telesar.sim.session import Session

#: (label, scenario, axes, law); the first row is the headline figure.
ROWS: tuple[tuple[str, str, str, str], ...] = (
    ("telesar / impedance", "telesar", "all", "impedance"),
    ("telesar / symmetric", "telesar", "all", "symmetric"),
    ("telesar / force_feedback", "telesar", "all", "force_feedback"),
    ("dual_master / impedance", "dual_master", "all", "impedance"),
    ("dual_master yaw / impedance", "dual_master", "yaw", "impedance"),
)
GOAL_EVERY = 50  # ticks between operator goals (20 Hz)
REFRESH = 100  # physics replays between refreshes of the scratch data
CLOCK = time.thread_time  # set by --wall to time.perf_counter


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _quat(R: np.ndarray) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R.ravel())
    return q.tolist()


class Script:
    """Hand goal around the home pose: x, y, z sway of 3, 6, 5 cm at 0.4, 1.1, 0.7 Hz, a
    0.2 rad wrist yaw wobble at 0.5 Hz and a 0.2 rad swivel sway at 0.3 Hz."""

    def __init__(self, session: Session) -> None:
        op = session.operator
        self.p0, self.R0, self.sw0 = op.p.copy(), op.R.copy(), float(op.swivel)
        self.k = 0

    def drive(self, session: Session) -> None:
        t = self.k * 1e-3
        self.k += GOAL_EVERY
        amp = np.array([0.03, 0.06, 0.05])
        w = 2.0 * math.pi * np.array([0.4, 1.1, 0.7])
        p = self.p0 + amp * np.sin(w * t)
        a = 0.2 * math.sin(2.0 * math.pi * 0.5 * t)
        sw = self.sw0 + 0.2 * math.sin(2.0 * math.pi * 0.3 * t)
        session.set_operator_goal(p, _quat(_rz(a) @ self.R0), sw)


def time_ticks(session: Session, script: Script, ticks: int) -> float:
    """Mean time [s] per tick of `step(GOAL_EVERY)` batches, a goal before each."""
    total, clock = 0.0, CLOCK
    for _ in range(max(1, ticks // GOAL_EVERY)):
        script.drive(session)
        t0 = clock()
        session.step(GOAL_EVERY)
        total += clock() - t0
    return total / (max(1, ticks // GOAL_EVERY) * GOAL_EVERY)


def time_step1(session: Session, script: Script, ticks: int) -> float:
    """Mean time [s] of one `step(1)`."""
    total, clock = 0.0, CLOCK
    for k in range(ticks):
        if k % GOAL_EVERY == 0:
            script.drive(session)
        t0 = clock()
        session.step(1)
        total += clock() - t0
    return total / ticks


class Physics:
    """The worlds' mj_step alone, in C, on scratch copies of the live worlds."""

    def __init__(self, session: Session) -> None:
        self.lib = load()
        self.worlds = session.rig.worlds
        self.scratch = [mujoco.MjData(w.model) for w in self.worlds]
        n = len(self.worlds)
        self.m = (ctypes.c_void_p * n)(*[w.model._address for w in self.worlds])
        self.d = (ctypes.c_void_p * n)(*[d._address for d in self.scratch])

    def time(self, steps: int) -> float:
        """Mean time [s] of one step of every world."""
        total, done, clock = 0.0, 0, CLOCK
        while done < steps:
            k = min(REFRESH, steps - done)
            for w, d in zip(self.worlds, self.scratch, strict=True):
                mujoco.mj_copyData(d, w.model, w.data)
            t0 = clock()
            self.lib.ts_step_worlds(self.m, self.d, len(self.worlds), k)
            total += clock() - t0
            done += k
        return total / steps


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90))


def measure(
    label: str, scenario: str, axes: str, law: str, batches: int, ticks: int, python_ticks: int
) -> dict[str, Any]:
    base = SessionConfig(scenario=scenario, axes=axes, law=law, telemetry_seconds=10.0)
    com = Session(replace(base, engine="compiled"))
    ref = Session(replace(base, engine="python"))
    scripts = {id(com): Script(com), id(ref): Script(ref)}
    for s in (com, ref):  # leave the home pose: the arms are moving when timing starts
        time_ticks(s, scripts[id(s)], 200)
    physics = Physics(com)
    tick_s, py_s, phys_s, step1_s = [], [], [], []
    for _ in range(batches):
        tick_s.append(time_ticks(com, scripts[id(com)], ticks))
        phys_s.append(physics.time(ticks))
        py_s.append(time_ticks(ref, scripts[id(ref)], python_ticks))
        step1_s.append(time_step1(com, scripts[id(com)], max(GOAL_EVERY, ticks // 5)))
    tick_us = statistics.median(tick_s) * 1e6
    py_us = statistics.median(py_s) * 1e6
    phys_us = statistics.median(phys_s) * 1e6
    return {
        "row": label,
        "scenario": scenario,
        "axes": axes,
        "law": law,
        "tick_us": round(tick_us, 2),
        "tick_p90_us": round(_p90(tick_s) * 1e6, 2),
        "python_tick_us": round(py_us, 2),
        "python_tick_p90_us": round(_p90(py_s) * 1e6, 2),
        "physics_us": round(phys_us, 2),
        "physics_p90_us": round(_p90(phys_s) * 1e6, 2),
        "step1_us": round(statistics.median(step1_s) * 1e6, 2),
        "tick_over_physics": round(tick_us / phys_us, 2),
        "python_over_tick": round(py_us / tick_us, 2),
        "realtime_factor": round(1000.0 / tick_us, 2),
        "status": com.status,
        "fault": com.fault,
        "python_status": ref.status,
    }


def machine() -> dict[str, Any]:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load_avg: list[float] | None = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load_avg = None
    return {
        "nproc": os.cpu_count(),
        "cpu": cpu,
        "loadavg": load_avg,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "pinocchio": pin.__version__,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--batches", type=int, default=7, help="batches per row (default 7)")
    ap.add_argument("--ticks", type=int, default=1000, help="compiled ticks per batch (default 1000)")
    ap.add_argument("--python-ticks", type=int, default=200, help="Python ticks per batch (default 200)")
    ap.add_argument("--rows", type=int, default=1, help="how many rows to run (default 1: the headline)")
    ap.add_argument("--wall", action="store_true", help="time wall-clock instead of thread CPU time")
    args = ap.parse_args(argv)
    global CLOCK
    CLOCK = time.perf_counter if args.wall else time.thread_time
    clock = "wall" if args.wall else "thread_cpu"
    rows = [
        measure(*r, batches=args.batches, ticks=args.ticks, python_ticks=args.python_ticks)
        for r in ROWS[: max(1, args.rows)]
    ]
    head = rows[0]
    if args.json:
        keys = (
            "tick_us",
            "tick_p90_us",
            "python_tick_us",
            "physics_us",
            "step1_us",
            "tick_over_physics",
            "python_over_tick",
            "realtime_factor",
        )
        out = {k: head[k] for k in keys}
        out.update(
            clock=clock,
            batches=args.batches,
            ticks_per_batch=args.ticks,
            python_ticks_per_batch=args.python_ticks,
            date=dt.date.today().isoformat(),
            machine=machine(),
            rows=rows,
        )
        print(json.dumps(out, indent=2))
        return
    m = machine()
    print(
        f"tick benchmark ({clock} time): {args.batches} batches per row, median of batch means; {m['nproc']} cores, "
        f"{m['cpu']}, load {m['loadavg']}; mujoco {m['mujoco']}, pinocchio {m['pinocchio']}"
    )
    header = (
        f"{'row':30s} {'tick us':>8s} {'python us':>10s} {'physics us':>11s} {'step(1) us':>11s} "
        f"{'tick/phys':>9s} {'py/tick':>8s} {'x realtime':>11s}  status"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        status = r["status"] if r["fault"] is None else f"{r['status']}: {r['fault']}"
        print(
            f"{r['row']:30s} {r['tick_us']:8.1f} {r['python_tick_us']:10.1f} {r['physics_us']:11.1f} "
            f"{r['step1_us']:11.1f} {r['tick_over_physics']:9.2f} {r['python_over_tick']:8.2f} "
            f"{r['realtime_factor']:11.1f}  {status}"
        )
    print("goals: tick <= 2 x physics, >= 40 x real time, python / tick >= 5")


if __name__ == "__main__":
    main()
