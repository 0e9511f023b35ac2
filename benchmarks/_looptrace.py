"""`telesar serve` with a watcher of its event loop, for `abuse.py --trace`: where the
loop's time goes while it is stalled.

A callback on the loop stamps a heartbeat every `PERIOD` s; a watcher thread samples the
loop thread's Python stack every `PERIOD` s while the heartbeat is older than `STALL` s
and counts the samples by the innermost frames of the project, starlette, uvicorn and
websockets (one sample ~ `PERIOD` s of stalled loop), each marked "busy" (the loop thread
was on a CPU: its own work) or "waiting" (for the GIL, or for a CPU). On SIGTERM the counts go to the file
named by TELESAR_LOOPTRACE as JSON {"period_s", "stall_s", "stalled_ms" (sampled),
"cpu_ms_while_stalled" (CPU time of each of the server's threads meanwhile, by name: who
had the GIL or the CPU), "samples": [[count, stack]]}.

    TELESAR_LOOPTRACE=out.json python benchmarks/_looptrace.py --host 127.0.0.1 --port 8000
"""

from __future__ import annotations

import argparse
import asyncio
import atexit
import collections
import json
import os
import signal
import sys
import threading
import time
import traceback

PERIOD = 0.002  # [s] heartbeat and sampling period
STALL = 0.010  # [s] a heartbeat older than this is a stall
DEPTH = 6  # frames kept per sample
KEEP = ("telesar", "starlette", "uvicorn", "websockets", "fastapi", "anyio", "asyncio", "h11")

counts: collections.Counter[tuple[str, ...]] = collections.Counter()
stall_cpu: collections.Counter[str] = collections.Counter()  # [ms] per thread name
stall_wall = [0.0]  # [ms] of stalled loop sampled
beat = [time.perf_counter()]


def _stack(frame: object) -> tuple[str, ...]:
    out = []
    for fs in traceback.extract_stack(frame)[::-1]:  # type: ignore[arg-type]
        if any(f"/{k}/" in fs.filename for k in KEEP):
            out.append(
                f"{fs.filename.rsplit('/', 2)[-2]}/{fs.filename.rsplit('/', 1)[-1]}:{fs.lineno} {fs.name}"
            )
        if len(out) >= DEPTH:
            break
    return tuple(out)


def _cpu_ns() -> dict[int, int]:
    """CPU time [ns] of each thread of this process (Linux schedstat)."""
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/schedstat") as f:
                out[int(tid)] = int(f.read().split()[0])
        except (OSError, ValueError, IndexError):
            pass
    return out


def _name(native_id: int) -> str:
    for t in threading.enumerate():
        if t.native_id == native_id:
            return t.name.rstrip("0123456789_-").split(" (")[0] or t.name
    return "other (C threads)"


def _watch(loop_thread: int) -> None:
    clock = time.pthread_getcpuclockid(loop_thread)
    wall0, cpu0, threads0 = time.perf_counter(), time.clock_gettime(clock), _cpu_ns()
    me = threading.get_native_id()
    while True:
        time.sleep(PERIOD)
        wall, cpu = time.perf_counter(), time.clock_gettime(clock)
        # The loop thread ran on a CPU for most of the interval (its own work), or did not
        # (waiting for the GIL, or for a CPU the machine's other processes had).
        state = "busy" if cpu - cpu0 >= 0.5 * (wall - wall0) else "waiting"
        stalled = wall - beat[0] > STALL
        threads = _cpu_ns() if stalled else {}
        if stalled:
            frame = sys._current_frames().get(loop_thread)
            if frame is not None:
                counts[(state, *_stack(frame))] += 1
            for tid, ns in threads.items():  # who ran while the loop stalled
                if tid != me and tid in threads0 and ns > threads0[tid]:
                    stall_cpu[_name(tid)] += (ns - threads0[tid]) / 1e6
            stall_wall[0] += (wall - wall0) * 1e3
        wall0, cpu0, threads0 = wall, cpu, threads or _cpu_ns()


async def _heartbeat() -> None:
    while True:
        beat[0] = time.perf_counter()
        await asyncio.sleep(PERIOD)


def _dump() -> None:
    path = os.environ.get("TELESAR_LOOPTRACE")
    if path:
        rows = [[n, list(s)] for s, n in counts.most_common(40)]
        with open(path, "w") as f:
            cpu = {k: round(v, 1) for k, v in stall_cpu.most_common()}
            out = {"period_s": PERIOD, "stall_s": STALL, "stalled_ms": round(stall_wall[0], 1)}
            json.dump({**out, "cpu_ms_while_stalled": cpu, "samples": rows}, f, indent=1)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    args = p.parse_args()
    from fastapi import FastAPI

    from telesar.api import app as app_module
    from telesar.api.server import serve

    make = app_module.create_app

    def create_app(*a: object, **k: object) -> FastAPI:
        app = make(*a, **k)  # type: ignore[arg-type]
        inner = app.router.lifespan_context

        def lifespan(app: FastAPI) -> object:
            cm = inner(app)

            class _CM:
                async def __aenter__(self) -> None:
                    asyncio.get_running_loop().create_task(_heartbeat())
                    threading.Thread(target=_watch, args=(threading.get_ident(),), daemon=True).start()
                    await cm.__aenter__()

                async def __aexit__(self, *exc: object) -> None:
                    await cm.__aexit__(*exc)

            return _CM()

        app.router.lifespan_context = lifespan  # type: ignore[assignment]
        return app

    import telesar.api.server as server_module

    server_module.create_app = create_app  # type: ignore[assignment]
    atexit.register(_dump)
    # uvicorn re-raises the SIGTERM it caught once it has shut down: exit, with atexit.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    serve(host=args.host, port=args.port)


if __name__ == "__main__":
    main()
