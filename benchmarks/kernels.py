"""Kernel benchmark: the C ports of the swivel IK and the safety shaping against Python.

The C kernels (backend/telesar/engine/csrc) are compiled with the engine's flags into a
temporary library together with a small timing loop (C calls timed in C, so no ctypes
overhead is counted). Inputs: `--n` random in-range
slave arm poses (solve_unchecked with q_ref and no limit check, as the session calls it) and
random master/slave torque commands near the limits (SafetyLayer.shape). Per call, the median
over `--repeats` batches of the batch mean [us]; also the largest deviation of C from Python
over the inputs (and of the watchdog's kinetic energy, relative).

    python benchmarks/kernels.py            # readable table
    python benchmarks/kernels.py --json     # one JSON object
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "engine"))
from _cbuild import build_library
from _ckernels import SOURCES, Kernels, SafetyState, f64, ptr

from telesar.kinematics import swivel as sw
from telesar.sim.safety import SafetyLayer
from telesar.sim.session import Session, SessionConfig

_TIMING_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "ts_swivel.h"
#include "ts_safety.h"
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
/* Mean seconds per solve over n inputs (P 3n, R 9n, phi n, ref 7n). */
double bench_swivel(const ts_swivel_geometry *g, int n, const double *P, const double *R, const double *phi,
                    const double *ref, double *q) {
    double E[3], t0 = now();
    for (int i = 0; i < n; i++) ts_swivel_solve(g, P + 3 * i, R + 9 * i, phi[i], ref + 7 * i, 0, q + 7 * i, E, 0);
    return (now() - t0) / n;
}
/* Mean seconds per shape over n ticks (q, qd, tau n x m). */
double bench_safety(ts_safety_state *s, const ts_safety_params *p, int n, const double *q, const double *qd,
                    const double *tau, double *out) {
    int m = p->n;
    double t0 = now();
    for (int i = 0; i < n; i++) ts_safety_shape(s, p, q + m * i, qd + m * i, tau + m * i, out + m * i);
    return (now() - t0) / n;
}
"""


def _median_us(fn: object, repeats: int) -> float:
    return 1e6 * statistics.median(fn() for _ in range(repeats))  # type: ignore[operator]


def _swivel_inputs(g: sw.ArmGeometry, n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    q = rng.uniform(g.q_min, g.q_max, (n, 7))
    P, R, phi = np.empty((n, 3)), np.empty((n, 3, 3)), np.empty(n)
    for i in range(n):
        P[i], R[i], E = sw.forward(q[i], g)
        phi[i] = sw.swivel_angle(P[i], E)
    ref = q + rng.normal(0.0, 0.05, q.shape)  # the last solution, as in the session
    return P, R, phi, ref


def run(n: int, repeats: int) -> dict[str, float | int]:
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as d:
        shim = Path(d) / "timing.c"
        shim.write_text(_TIMING_C)
        lib = build_library([*SOURCES, shim], d, name="ts_bench")
    k = Kernels(lib)
    out: dict[str, float | int] = {"n": n, "repeats": repeats}

    # Swivel IK.
    g = sw.ArmGeometry.from_mjcf()
    cg = k.swivel_geometry(g)
    P, R, phi, ref = _swivel_inputs(g, n, rng)
    refs = [r.tolist() for r in ref]
    qc = np.empty((n, 7))
    lib.bench_swivel.restype = ctypes.c_double
    args = (ctypes.byref(cg), n, ptr(f64(P)), ptr(f64(R)), ptr(f64(phi)), ptr(f64(ref)), ptr(qc))

    def py_swivel() -> float:
        t0 = time.perf_counter()
        for i in range(n):
            sw.solve_unchecked(P[i], R[i], phi[i], refs[i], False, g)
        return (time.perf_counter() - t0) / n

    out["swivel_python_us"] = _median_us(py_swivel, repeats)
    out["swivel_c_us"] = _median_us(lambda: lib.bench_swivel(*args), repeats)
    dev = 0.0
    for i in range(n):
        q_py, _ = sw.solve_unchecked(P[i], R[i], phi[i], refs[i], False, g)
        dev = max(dev, float(np.max(np.abs(np.asarray(q_py) - qc[i]))))
    out["swivel_max_abs_dev_rad"] = dev

    # Safety shaping, slave arm (7 joints).
    s = Session(SessionConfig(scenario="telesar"))
    layer, home = s.safety[1], s.rig.slave.home_q
    lim = layer.limits
    m = lim.tau.size
    lo = np.where(np.isfinite(lim.q_min), lim.q_min, -math.pi)
    hi = np.where(np.isfinite(lim.q_max), lim.q_max, math.pi)
    q = rng.uniform(lo - 0.05, hi + 0.05, (n, m))
    qd = rng.uniform(-1.5, 1.5, (n, m)) * lim.speed
    tau = rng.uniform(-1.2, 1.2, (n, m)) * lim.tau
    py = SafetyLayer(layer.arm, lim, home, layer.dt)
    p = k.safety_params(layer, np.diag(layer.arm.mass_matrix(home)))
    st = SafetyState()
    shaped = np.empty((n, m))
    lib.bench_safety.restype = ctypes.c_double
    sargs = (ctypes.byref(st), ctypes.byref(p), n, ptr(f64(q)), ptr(f64(qd)), ptr(f64(tau)), ptr(shaped))

    def py_safety() -> float:
        t0 = time.perf_counter()
        for i in range(n):
            py.shape(q[i], qd[i], tau[i])
        return (time.perf_counter() - t0) / n

    out["safety_python_us"] = _median_us(py_safety, repeats)
    out["safety_c_us"] = _median_us(lambda: lib.bench_safety(*sargs), repeats)
    ref_shape = np.array(
        [SafetyLayer(layer.arm, lim, home, layer.dt).shape(q[i], qd[i], tau[i]) for i in range(n)]
    )
    out["safety_max_abs_dev_nm"] = float(np.max(np.abs(ref_shape - shaped)))
    # Kinetic energy of the watchdog: numpy's blocked OpenBLAS product is not reproduced bit for bit.
    rel = 0.0
    for i in range(0, n, 5):
        M = layer.arm.mass_matrix(q[i])
        want = 0.5 * float(qd[i] @ M @ qd[i])
        got = k.lib.ts_kinetic_energy(m, ptr(f64(qd[i])), ptr(f64(M)))
        rel = max(rel, abs(got - want) / abs(want))
    out["energy_max_rel_dev"] = rel
    out["swivel_speedup"] = out["swivel_python_us"] / out["swivel_c_us"]
    out["safety_speedup"] = out["safety_python_us"] / out["safety_c_us"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--n", type=int, default=500, help="inputs per batch (default 500)")
    ap.add_argument("--repeats", type=int, default=9, help="batches (default 9)")
    args = ap.parse_args()
    out = run(args.n, args.repeats)
    if args.json:
        print(json.dumps(out, indent=2))
        return
    for key, value in out.items():
        print(f"{key:28s} {value:.4g}" if isinstance(value, float) else f"{key:28s} {value}")


if __name__ == "__main__":
    main()
