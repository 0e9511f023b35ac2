"""`telesar serve` with a watcher of its event loop, for `abuse.py --trace`: where the
loop's time goes while it is stalled.

A callback on the loop stamps a heartbeat every `PERIOD` s; a watcher thread samples the
loop thread's Python stack every `PERIOD` s while the heartbeat is older than `STALL` s
and counts the samples by the innermost frames of the project, starlette, uvicorn and
websockets (one sample ~ `PERIOD` s of stalled loop). On SIGTERM the counts go to the file
named by TELESAR_LOOPTRACE as JSON {"period_s", "stall_s", "samples": [[count, stack]]}.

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


def _watch(loop_thread: int) -> None:
    while True:
        time.sleep(PERIOD)
        if time.perf_counter() - beat[0] > STALL:
            frame = sys._current_frames().get(loop_thread)
            if frame is not None:
                counts[_stack(frame)] += 1


async def _heartbeat() -> None:
    while True:
        beat[0] = time.perf_counter()
        await asyncio.sleep(PERIOD)


def _dump() -> None:
    path = os.environ.get("TELESAR_LOOPTRACE")
    if path:
        rows = [[n, list(s)] for s, n in counts.most_common(40)]
        with open(path, "w") as f:
            json.dump({"period_s": PERIOD, "stall_s": STALL, "samples": rows}, f, indent=1)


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
