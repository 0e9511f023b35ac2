"""Tick cost with a passivity tool on (telesar.control.passivity), compiled vs Python.

The drive of benchmarks/tick.py (a scripted operator goal every 50 ticks, only
`Session.step(50)` timed, this thread's CPU time) on the telesar rig with a fixed channel
delay, for each row: the compiled tick with the tool (`tick_us`), the compiled tick with
no tool (`plain_tick_us`, the tool's own cost is the difference) and the Python reference
tick with the tool (`python_tick_us`). Batches alternate; each figure is the median over
batches of the batch mean.

    python benchmarks/passivity_tick.py            # readable table
    python benchmarks/passivity_tick.py --json     # one JSON object
    python benchmarks/passivity_tick.py --network  # jitter and loss on the 40 ms delay too
"""

from __future__ import annotations

import argparse
import json
import statistics
from dataclasses import replace
from typing import Any

from telesar.sim.config import SessionConfig
from telesar.sim.session import Session
from tick import Script, machine, time_ticks

#: (law, tool); wave variables need the position-force law.
ROWS = (("impedance", "tdpa"), ("symmetric", "tdpa"), ("force_feedback", "tdpa"), ("force_feedback", "wave"))
DELAY_TICKS = 40  # one way [ms]
#: `--network`: the network model (sim/network.py) on the same delay, with jitter and loss.
NETWORK = {"delay_ms": DELAY_TICKS, "jitter_ms": 5, "loss": 0.1}


def measure(
    law: str, tool: str, batches: int, ticks: int, python_ticks: int, network: bool = False
) -> dict[str, Any]:
    base = SessionConfig(
        scenario="telesar",
        law=law,
        channel_delay_ticks=DELAY_TICKS,
        network=NETWORK if network else None,
        telemetry_seconds=10.0,
        passivity={"tool": tool},
    )
    runs = {
        "tick": Session(replace(base, engine="compiled")),
        "plain": Session(replace(base, engine="compiled", passivity=None)),
        "python": Session(replace(base, engine="python")),
    }
    scripts = {k: Script(s) for k, s in runs.items()}
    for k, s in runs.items():  # leave the home pose: the arms are moving when timing starts
        time_ticks(s, scripts[k], 200)
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(batches):
        for k, s in runs.items():
            times[k].append(time_ticks(s, scripts[k], python_ticks if k == "python" else ticks))
    com = runs["tick"]
    assert com._engine.supported() is None, com._engine.supported()  # it ran compiled
    us = {k: statistics.median(v) * 1e6 for k, v in times.items()}
    return {
        "law": law,
        "tool": tool,
        "delay_ms": DELAY_TICKS,
        "network": com.network_state()["settings"] if network else None,
        "tick_us": round(us["tick"], 2),
        "plain_tick_us": round(us["plain"], 2),
        "python_tick_us": round(us["python"], 2),
        "python_over_tick": round(us["python"] / us["tick"], 2),
        "dissipated_J": com.passivity_state()["dissipated_J"],
        "status": com.status,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--batches", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=1000, help="compiled ticks per batch")
    ap.add_argument("--python-ticks", type=int, default=200, help="Python ticks per batch")
    ap.add_argument("--network", action="store_true", help=f"a network model on too: {NETWORK}")
    args = ap.parse_args()
    rows = [
        measure(law, tool, args.batches, args.ticks, args.python_ticks, args.network) for law, tool in ROWS
    ]
    if args.json:
        print(json.dumps({"machine": machine(), "rows": rows}))
        return
    net = f", network {NETWORK}" if args.network else ""
    print(f"telesar rig, {DELAY_TICKS} ms each way{net}; per tick [us] (CPU time)")
    print(f"{'law / tool':26} {'compiled':>9} {'no tool':>8} {'python':>8} {'py/comp':>8}")
    for r in rows:
        print(
            f"{r['law'] + ' / ' + r['tool']:26} {r['tick_us']:9.2f} {r['plain_tick_us']:8.2f} "
            f"{r['python_tick_us']:8.2f} {r['python_over_tick']:8.2f}"
        )


if __name__ == "__main__":
    main()
