"""Where runs execute. `completed(fn, items, backend, address, workers)` calls `fn` on every
item and yields `(index, result)` as each run finishes, on one of three backends:

- "local": processes on this machine (forked: the children start with this process's imports);
- "dask": the Dask scheduler at `address` (tcp://host:port), or a local cluster started for
  the call and closed after it;
- "ray": the Ray cluster at `address` (host:port of its GCS, ray://host:port for Ray Client,
  or auto), or a local one started for the call and shut down after it (`ray_local`, in a
  child process, listening on the loopback only). The call ships this
  process's telesar package (with the robot models) to the workers, so a cluster runs the
  caller's code whatever telesar its nodes have; the nodes need the third-party packages
  (numpy, mujoco, pin) and Ray and Python versions equal to the caller's.

Each run is a deterministic function of its item (an experiment, a contact run), so every
backend gives the same results: one after another, side by side or on a cluster.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import os
import shutil
import socket
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

from telesar.errors import BackendError, ParameterError
from telesar.experiments import ray_local, registry

BACKENDS = ("local", "dask", "ray")
EXTRA = "sweep"  # the pyproject extra that brings Dask and Ray
CONNECT_TIMEOUT = 30.0  # s: to reach a cluster's address (Ray and Dask may then take longer to start)

T = TypeVar("T")
R = TypeVar("R")
Runner = Callable[[Callable[[Any], Any], list[Any], str | None, int], Iterator[tuple[int, Any]]]


def _workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def completed(
    fn: Callable[[T], R],
    items: Sequence[T],
    backend: str = "local",
    address: str | None = None,
    workers: int = 0,
) -> Iterator[tuple[int, R]]:
    """`(index into items, fn(item))` in the order the runs finish. `workers`: processes
    (local; 1: in this process) or the size of a cluster started for the call (0: one per
    core); a cluster at `address` has its own size. Raises ParameterError for an unknown
    backend, BackendError when the backend is not installed or `address` cannot be reached."""
    if backend not in BACKENDS:
        raise ParameterError("backend", f"unknown backend {backend!r}", ", ".join(BACKENDS))
    if backend == "local" and address is not None:
        raise ParameterError(
            "address", "the local backend runs on this machine", "dask or ray with an address"
        )
    if not items:
        return iter(())
    return _RUNNERS[backend](fn, list(items), address, workers if workers > 0 else _workers())


def _local(
    fn: Callable[[Any], Any], items: list[Any], address: str | None, workers: int
) -> Iterator[tuple[int, Any]]:
    count = min(len(items), workers)
    if count <= 1:
        for i, item in enumerate(items):
            yield i, fn(item)
        return
    # fork: the children start with this process's imports (no second start-up cost).
    ctx = multiprocessing.get_context(
        "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    )
    pool = ProcessPoolExecutor(max_workers=count, mp_context=ctx)
    try:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        for f in as_completed(futures):
            yield futures[f], f.result()
    finally:  # also when the caller stops early: drop the runs not started
        pool.shutdown(wait=True, cancel_futures=True)


def _dask(
    fn: Callable[[Any], Any], items: list[Any], address: str | None, workers: int
) -> Iterator[tuple[int, Any]]:
    distributed = _require("distributed", "dask")
    cluster = None
    if address is None:  # no scheduler given: a local one for this call, on the loopback only
        cluster = distributed.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
        )
        address = cluster.scheduler_address
    else:
        _probe(address, "Dask scheduler")
    try:
        try:
            client = distributed.Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise BackendError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
        with client:
            futures = [client.submit(fn, item, pure=False) for item in items]
            index = {f.key: i for i, f in enumerate(futures)}
            for done in distributed.as_completed(futures):
                yield index[done.key], done.result()
    finally:
        if cluster is not None:
            cluster.close()


def _ray(
    fn: Callable[[Any], Any], items: list[Any], address: str | None, workers: int
) -> Iterator[tuple[int, Any]]:
    if address is None and "ray" not in sys.modules:
        # Our own cluster listens on the loopback only, and a client of such a cluster must
        # know it when ray is imported (if it already was, the cluster is Ray's default).
        os.environ.update(ray_local.LOOPBACK)
    ray = _require("ray", "ray")
    if ray.is_initialized():  # a job's code goes with ray.init, so the connection must be ours
        raise BackendError("this process is already connected to Ray: ray.shutdown() first")
    if address is not None:
        yield from _on_ray(ray, fn, items, address)
        return
    with ray_local.local_cluster(workers) as head:
        yield from _on_ray(ray, fn, items, head.address)


def _on_ray(
    ray: ModuleType, fn: Callable[[Any], Any], items: list[Any], address: str
) -> Iterator[tuple[int, Any]]:
    """The runs as one Ray job on the cluster at `address`; the job ends with the call."""
    _probe(address, "Ray cluster")
    stage = _package_copy()
    try:
        try:
            ray.init(
                address=address,
                runtime_env={"py_modules": [str(stage / "telesar")]},  # uploaded by ray.init
                logging_level=logging.WARNING,
                log_to_driver=False,
            )
        except (ConnectionError, TimeoutError, RuntimeError, ValueError) as exc:
            raise BackendError(f"cannot connect to the Ray cluster at {address}: {exc}") from None
        task = ray.remote(num_cpus=1)(fn)
        refs = [task.remote(item) for item in items]
        index = {ref: i for i, ref in enumerate(refs)}
        pending = refs
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield index[ref], ray.get(ref)
    finally:  # the job ends: the cluster drops its runs and workers
        ray.shutdown()
        shutil.rmtree(stage, ignore_errors=True)


_RUNNERS: dict[str, Runner] = {"local": _local, "dask": _dask, "ray": _ray}


def _require(module: str, backend: str) -> ModuleType:
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise BackendError(
            f"the {backend} backend needs {module}, which is not installed ({exc}): "
            f"pip install 'telesar[{EXTRA}]'"
        ) from None


def _probe(address: str, what: str) -> None:
    """Fail at once, naming the address, when nothing listens at a host:port (Dask would wait
    its timeout; Ray retries for minutes and then exits the process). Other addresses (auto,
    other schemes) go to the backend as given."""
    scheme, _, rest = address.rpartition("://")
    host, sep, port = rest.rpartition(":")
    if scheme not in ("", "tcp", "tls", "ray") or not sep or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT).close()
    except OSError as exc:
        raise BackendError(f"cannot connect to the {what} at {address}: {exc.strerror or exc}") from None


def _package_copy() -> Path:
    """A temporary copy of this process's telesar package with the robot models inside it
    (the bundled layout `telesar.paths.models_dir` finds), for Ray to ship to its workers."""
    import telesar
    from telesar.paths import models_dir

    stage = Path(tempfile.mkdtemp(prefix="telesar-ray-"))
    pkg = stage / "telesar"
    shutil.copytree(Path(telesar.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    if not (pkg / "models").exists():
        shutil.copytree(models_dir(), pkg / "models")
    return stage


def _run(name: str) -> registry.Result:
    """In a worker process: `registry.run` as this process has it (a forked worker sees
    what the parent's module holds)."""
    return registry.run(name)


def run_many(names: Sequence[str], workers: int = 0) -> dict[str, registry.Result]:
    """Results of `names` (validated first: UnknownNameError names the valid ones), keyed
    in the order given; `workers` processes (0: one per core; 1: in this process)."""
    for name in names:
        registry.get(name)
    results = dict(completed(_run, list(names), "local", workers=workers))
    return {name: results[i] for i, name in enumerate(names)}
