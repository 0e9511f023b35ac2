"""Tick benchmark: the cost of one bilateral control tick beside its engine floor.

One tick of `Session` (telesar scenario: 6-DOF master and 7-DOF slave in two MuJoCo worlds,
impedance law, F/T sensors, encoders, elbow accelerometer and swivel IK, channel, operator
hand, fault checks, telemetry) is timed while a scripted operator target moves the arms
(a slow Lissajous of the hand with a wrist wobble and a swivel sway, set every tick with
`Operator.set_target`; only `Session.step(1)` is timed).

The floor is the same MuJoCo and Pinocchio calls the tick makes, with no Python glue: one
tick is run with every `mujoco.mj*` and Boost.Python `pinocchio` function wrapped to record
its arguments (arrays copied), and that call list is replayed as straight-line code
(`fn0(a, b); fn1(c, d); ...`) on the same models and states. MuJoCo calls run on scratch
copies of the worlds' MjData, refreshed from the live worlds every 100 replays (untimed), so
the replayed `mj_step`s see the tick's state, contacts and applied forces.

Tick and floor batches alternate in one run. Reported per tick: the median and 90th
percentile over batches of the batch mean [us]; ratio = tick / floor; realtime_factor =
1 ms / tick (how many times faster than the 1 kHz real-time rate, on one core).

    python benchmarks/tick.py            # readable table
    python benchmarks/tick.py --json     # one JSON object (first row's figures at top level)
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin

from telesar.sim.config import Environment, SessionConfig
from telesar.sim.session import Session

#: (label, scenario, axes, law); the first row is the headline figure.
ROWS: tuple[tuple[str, str, str, str], ...] = (
    ("telesar / impedance", "telesar", "all", "impedance"),
    ("telesar / symmetric", "telesar", "all", "symmetric"),
    ("telesar / force_feedback", "telesar", "all", "force_feedback"),
    ("dual_master / impedance", "dual_master", "all", "impedance"),
    ("dual_master yaw / impedance", "dual_master", "yaw", "impedance"),
)
REFRESH = 100  # floor replays between refreshes of the scratch MuJoCo data


# -- the scripted operator ---------------------------------------------------------------------
def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Script:
    """Hand target around the home pose: x, y, z sway of 3, 6, 5 cm at 0.4, 1.1, 0.7 Hz, a
    0.2 rad wrist yaw wobble at 0.5 Hz and a 0.2 rad swivel sway at 0.3 Hz."""

    def __init__(self, session: Session) -> None:
        op = session.operator
        self.p0, self.R0, self.sw0 = op.p.copy(), op.R.copy(), float(op.swivel)
        self.k = 0

    def drive(self, session: Session) -> None:
        t = self.k * 1e-3
        self.k += 1
        amp = np.array([0.03, 0.06, 0.05])
        w = 2.0 * math.pi * np.array([0.4, 1.1, 0.7])
        p = self.p0 + amp * np.sin(w * t)
        v = amp * w * np.cos(w * t)
        wa = 2.0 * math.pi * 0.5
        a = 0.2 * math.sin(wa * t)
        omega = np.array([0.0, 0.0, 0.2 * wa * math.cos(wa * t)])
        ws = 2.0 * math.pi * 0.3
        sw = self.sw0 + 0.2 * math.sin(ws * t)
        session.operator.set_target(p, _rz(a) @ self.R0, v, omega, sw, 0.2 * ws * math.cos(ws * t))


# -- the floor: record one tick's engine calls, replay them as straight-line code ---------------
def _engine_functions() -> list[tuple[Any, str, Any]]:
    out = []
    for name in dir(mujoco):
        fn = getattr(mujoco, name)
        if name.startswith(("mj_", "mju_", "mjd_")) and callable(fn):
            out.append((mujoco, name, fn))
    for name in dir(pin):
        fn = getattr(pin, name)
        if type(fn).__name__ == "function" and type(fn).__module__ == "Boost.Python":
            out.append((pin, name, fn))
    return out


@dataclass
class Floor:
    run: Callable[[], None]  # one replay of the tick's engine calls
    refresh: Callable[[], None]  # copy the live worlds into the scratch data
    names: list[str]  # the calls, in order


def record_floor(session: Session, script: Script) -> Floor:
    """Run one tick with the engine functions wrapped; return its calls as a replay."""
    worlds = {id(w.data): w for w in session.rig.worlds}
    scratch = {key: mujoco.MjData(w.model) for key, w in worlds.items()}
    calls: list[tuple[str, Any, tuple[Any, ...]]] = []

    def freeze(a: Any) -> Any:
        if isinstance(a, mujoco.MjData):
            return scratch[id(a)]
        if isinstance(a, np.ndarray):
            return a.copy()
        return a

    def wrap(name: str, fn: Any) -> Callable[..., Any]:
        def recorder(*args: Any, **kwargs: Any) -> Any:
            if kwargs:
                raise RuntimeError(f"{name} called with keywords; the replay takes positions only")
            calls.append((name, fn, tuple(freeze(a) for a in args)))
            return fn(*args)

        return recorder

    funcs = _engine_functions()
    script.drive(session)
    try:
        for mod, name, fn in funcs:
            setattr(mod, name, wrap(name, fn))
        session.step(1)
    finally:
        for mod, name, fn in funcs:
            setattr(mod, name, fn)
    ns: dict[str, Any] = {}
    lines = []
    for i, (_, fn, args) in enumerate(calls):
        ns[f"f{i}"] = fn
        names = []
        for j, a in enumerate(args):
            ns[f"a{i}_{j}"] = a
            names.append(f"a{i}_{j}")
        lines.append(f"    f{i}({', '.join(names)})")
    src = "def replay():\n" + ("\n".join(lines) if lines else "    pass") + "\n"
    exec(src, ns)

    def refresh() -> None:
        for key, w in worlds.items():
            mujoco.mj_copyData(scratch[key], w.model, w.data)

    return Floor(ns["replay"], refresh, [name for name, _, _ in calls])


# -- measurement -------------------------------------------------------------------------------
def time_ticks(session: Session, script: Script, n: int) -> float:
    """Mean wall time [s] of one `step(1)` over n ticks, the target moving every tick."""
    total = 0.0
    clock = time.perf_counter
    for _ in range(n):
        script.drive(session)
        t0 = clock()
        session.step(1)
        total += clock() - t0
    return total / n


def time_floor(floor: Floor, n: int) -> float:
    """Mean wall time [s] of one replay of the tick's engine calls."""
    total = 0.0
    clock = time.perf_counter
    run = floor.run
    done = 0
    while done < n:
        k = min(REFRESH, n - done)
        floor.refresh()
        t0 = clock()
        for _ in range(k):
            run()
        total += clock() - t0
        done += k
    return total / n


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90))


def measure(label: str, scenario: str, axes: str, law: str, batches: int, ticks: int) -> dict[str, Any]:
    session = Session(
        SessionConfig(
            scenario=scenario, axes=axes, law=law, environment=Environment(), telemetry_seconds=10.0
        )
    )
    script = Script(session)
    for _ in range(200):  # leave the home pose: the arms are moving when timing starts
        script.drive(session)
        session.step(1)
    tick_s, floor_s = [], []
    calls: list[str] = []
    for _ in range(batches):
        floor = record_floor(session, script)
        calls = floor.names
        tick_s.append(time_ticks(session, script, ticks))
        floor_s.append(time_floor(floor, ticks))
    tick_us = statistics.median(tick_s) * 1e6
    floor_us = statistics.median(floor_s) * 1e6
    return {
        "row": label,
        "scenario": scenario,
        "axes": axes,
        "law": law,
        "tick_us": round(tick_us, 2),
        "tick_p90_us": round(_p90(tick_s) * 1e6, 2),
        "floor_us": round(floor_us, 2),
        "floor_p90_us": round(_p90(floor_s) * 1e6, 2),
        "ratio": round(tick_us / floor_us, 2),
        "realtime_factor": round(1000.0 / tick_us, 2),
        "status": session.status,
        "fault": session.fault,
        "floor_calls": calls,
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
    return {
        "nproc": os.cpu_count(),
        "cpu": cpu,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "pinocchio": pin.__version__,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--batches", type=int, default=20, help="batches per row (default 20)")
    ap.add_argument("--ticks", type=int, default=1000, help="ticks per batch (default 1000)")
    ap.add_argument("--rows", type=int, default=len(ROWS), help="how many rows to run (default all)")
    args = ap.parse_args(argv)
    rows = [measure(*r, batches=args.batches, ticks=args.ticks) for r in ROWS[: max(1, args.rows)]]
    head = rows[0]
    if args.json:
        out = {
            "tick_us": head["tick_us"],
            "tick_p90_us": head["tick_p90_us"],
            "floor_us": head["floor_us"],
            "floor_p90_us": head["floor_p90_us"],
            "ratio": head["ratio"],
            "realtime_factor": head["realtime_factor"],
            "batches": args.batches,
            "ticks_per_batch": args.ticks,
            "date": dt.date.today().isoformat(),
            "machine": machine(),
            "rows": rows,
        }
        print(json.dumps(out, indent=2))
        return
    m = machine()
    print(
        f"tick benchmark: {args.batches} batches x {args.ticks} ticks per row, median (p90) of "
        f"batch means; {m['nproc']} cores, {m['cpu']}; python {m['python']}, numpy {m['numpy']}, "
        f"mujoco {m['mujoco']}, pinocchio {m['pinocchio']}"
    )
    header = f"{'row':30s} {'tick us':>16s} {'floor us':>16s} {'ratio':>6s} {'x realtime':>11s}  status"
    print(header)
    print("-" * len(header))
    for r in rows:
        tick = f"{r['tick_us']:.1f} ({r['tick_p90_us']:.1f})"
        floor = f"{r['floor_us']:.1f} ({r['floor_p90_us']:.1f})"
        status = r["status"] if r["fault"] is None else f"{r['status']}: {r['fault']}"
        print(
            f"{r['row']:30s} {tick:>16s} {floor:>16s} {r['ratio']:6.2f} {r['realtime_factor']:11.1f}  {status}"
        )
    print(
        f"\nfloor calls per tick ({head['row']}): {len(head['floor_calls'])}: {', '.join(head['floor_calls'])}"
    )
    print("target: tick <= 3x floor and >= 20x real time (tick <= 50 us)")


if __name__ == "__main__":
    main()
