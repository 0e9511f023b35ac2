"""A local Ray cluster in its own process, for tests and benchmarks (test support: on the
path through pytest's `pythonpath` setting; benchmarks add tests/support themselves).

`with ray_head(num_cpus) as head:` starts a local Ray cluster the way a sweep without an
address does (`telesar.experiments.ray_local`: `ray.init(num_cpus=..., include_dashboard=False)`
in a child process, loopback only), but with no PYTHONPATH and another working directory, so
its workers do not see the caller's source tree; yields its GCS address (`head.address`)
and, on exit, notes its Ray processes (`head.processes`) and shuts it down.
`descendants(pid)` lists a process tree (Linux /proc), `ray_processes(pid)` the Ray ones in
it, `wait_gone` polls until such processes have ended: nothing may be left behind.
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from telesar.experiments import ray_local
from telesar.experiments.ray_local import LOOPBACK, local_cluster

__all__ = ["LOOPBACK", "Head", "alive", "descendants", "ray_head", "ray_processes", "wait_gone"]


@dataclass
class Head:
    address: str
    pid: int
    processes: dict[int, str] = field(default_factory=dict)  # its tree while it ran: pid -> cmdline


def descendants(pid: int) -> dict[int, str]:
    """pid -> command line of every live (not zombie) process below `pid`."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if state != "Z":
            children.setdefault(int(ppid), []).append(int(d.name))
    out: dict[int, str] = {}
    todo = list(children.get(pid, []))
    while todo:
        p = todo.pop()
        out[p] = _cmdline(p)
        todo.extend(children.get(p, []))
    return out


def ray_processes(pid: int) -> dict[int, str]:
    """The Ray processes below `pid`: a local cluster's child (ray_local), Ray's servers and
    agents (programs and scripts in the ray package) and its workers (named ray::...). Other
    children, such as multiprocessing's resource tracker, live as long as their parent."""
    spec = importlib.util.find_spec("ray")  # where ray is installed (not imported)
    marks = [d + os.sep for d in (spec.submodule_search_locations or [])] if spec else []
    marks.append(str(Path(ray_local.__file__).resolve()))
    return {
        p: cmd
        for p, cmd in descendants(pid).items()
        if cmd.startswith("ray::") or any(m in cmd for m in marks)
    }


def alive(processes: dict[int, str]) -> dict[int, str]:
    """Those of `processes` still running the same command line (not zombies)."""
    out = {}
    for p, cmd in processes.items():
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z" and _cmdline(p) == cmd:
            out[p] = cmd
    return out


def wait_gone(processes: dict[int, str], timeout: float = ray_local.STOP_TIMEOUT) -> dict[int, str]:
    """Poll until none of `processes` runs; those still running after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while (left := alive(processes)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


@contextmanager
def ray_head(num_cpus: int = 2) -> Iterator[Head]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | LOOPBACK
    with tempfile.TemporaryDirectory(prefix="ray-head-") as cwd, local_cluster(num_cpus, env, cwd) as h:
        head = Head(address=h.address, pid=h.pid)
        yield head
        head.processes = ray_processes(h.pid)
