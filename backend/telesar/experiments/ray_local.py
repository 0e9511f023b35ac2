"""A local Ray cluster in a child process, for a sweep given no address (and for tests).

`with local_cluster(num_cpus) as head:` runs this file as a script (it imports only ray) that
calls `ray.init(num_cpus=..., include_dashboard=False)`, prints the cluster's GCS address
and keeps the cluster up until its stdin closes; the caller connects to `head.address` like
to any cluster. In a child process because Ray gives a starting node a fixed 30 s to
register, which a loaded machine can miss: the child then exits with Ray's error, its
processes go with it, and another attempt starts clean. Also, if the caller dies, the
child's stdin closes and the cluster shuts down.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

# Ray's single-machine mode: its servers on 127.0.0.1 only. Ray reads it when it is imported,
# in the cluster's processes and in a client that connects to such a cluster.
LOOPBACK = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
ATTEMPTS = 3
START_TIMEOUT = 300.0  # s per attempt: generous, Ray starts slowly on a loaded machine
STOP_TIMEOUT = 120.0  # s


@dataclass(frozen=True)
class Head:
    address: str  # the GCS, host:port
    pid: int  # the child process (Ray's processes run below it)


@contextmanager
def local_cluster(
    num_cpus: int, env: Mapping[str, str] | None = None, cwd: str | None = None
) -> Iterator[Head]:
    """A running cluster of `num_cpus` CPUs; shut down (and the child gone) on exit. `env`:
    the child's environment (default: this process's); BackendError if it does not start."""
    errors: list[str] = []
    for _ in range(ATTEMPTS):
        with tempfile.TemporaryFile("w+") as log:
            proc = subprocess.Popen(
                [sys.executable, "-P", str(Path(__file__).resolve()), str(num_cpus)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=log,
                cwd=cwd,
                env=dict(os.environ if env is None else env),
                text=True,
            )
            assert proc.stdin is not None and proc.stdout is not None
            try:
                ready, _, _ = select.select([proc.stdout], [], [], START_TIMEOUT)
                address = proc.stdout.readline().strip() if ready else ""
                if address:
                    yield Head(address=address, pid=proc.pid)
                    return
            finally:
                proc.stdin.close()  # the child shuts Ray down and exits
                try:
                    proc.wait(STOP_TIMEOUT)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            log.seek(0)
            tail = [line for line in log.read().splitlines() if line.strip()][-1:]
            errors.append(tail[0] if tail else f"exit {proc.returncode}")
    from telesar.errors import BackendError  # not at the top: as a script this file imports only ray

    raise BackendError(f"a local Ray cluster did not start in {ATTEMPTS} attempts: {errors[-1]}")


def _serve(num_cpus: int) -> None:
    import logging

    import ray

    ray.init(num_cpus=num_cpus, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    print(ray.get_runtime_context().gcs_address, flush=True)
    sys.stdin.read()  # until the parent closes it (or dies)
    ray.shutdown()


if __name__ == "__main__":
    _serve(int(sys.argv[1]))
