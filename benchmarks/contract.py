"""Schemathesis against a running `telesar serve`: every operation of /openapi.json with
generated inputs, checking that no answer is a server error and that every answer has a
documented status code, content type and body (response-schema conformance).

    python benchmarks/contract.py              # 2 minutes (the issue's acceptance run)
    python benchmarks/contract.py --seconds 20 --json

The server runs with its rate limits off (a fuzzer is one client sending as fast as it
can; the limits have their own tests) and a fresh data folder. Prints schemathesis's
summary, or with --json one object {"seconds", "exit_code", "failures", "errors"}; the
exit code is schemathesis's (0: no failures, no errors).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

CHECKS = "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance"


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(url: str, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.25)
    raise SystemExit(f"server at {url} did not start")


def run(seconds: float, workers: int = 1) -> dict[str, object]:
    data = Path(tempfile.mkdtemp(prefix="telesar-contract-"))
    port = _port()
    env = {
        **os.environ,
        "TELESAR_DATA_DIR": str(data),
        "TELESAR_RATE_LIMIT": "0",
        "TELESAR_READ_RATE_LIMIT": "0",
        "TELESAR_LOG_LEVEL": "warning",
    }
    server = subprocess.Popen(
        [sys.executable, "-m", "telesar", "serve", "--host", "127.0.0.1", "--port", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        base = f"http://127.0.0.1:{port}"
        _wait(f"{base}/api/health")
        st = shutil.which("st", path=str(Path(sys.executable).parent)) or "st"
        cmd = [
            st,
            "run",
            f"{base}/openapi.json",
            "--checks",
            CHECKS,
            "--max-time",
            str(max(1, round(seconds))),
            "--workers",
            str(workers),
            "--request-timeout",
            "30",
            "--generation-deterministic",
        ]
        # In the scratch folder: schemathesis keeps a cache (.schemathesis/) in its cwd.
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds * 3 + 120, cwd=data)
    finally:
        server.terminate()
        server.wait(15)
        shutil.rmtree(data, ignore_errors=True)
    out = proc.stdout + proc.stderr
    failures = re.findall(r"(\d+) failures?", out)
    errors = re.findall(r"(\d+) errors?", out)
    return {
        "seconds": seconds,
        "exit_code": proc.returncode,
        "failures": int(failures[-1]) if failures else 0,
        "errors": int(errors[-1]) if errors else 0,
        "output": out,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=120.0, help="schemathesis time budget [s]")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    result = run(args.seconds)
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "output"}))
    else:
        print(result["output"])
    return int(result["exit_code"])  # type: ignore[call-overload]


if __name__ == "__main__":
    sys.exit(main())
