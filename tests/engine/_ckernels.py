"""ctypes bindings of the C kernels (ts_swivel, ts_safety, ts_sensors, ts_operator), for the
tests that compare them with the Python reference and for benchmarks/kernels.py.

`load(out_dir)` compiles every kernel into one library with `_cbuild.build_library` and
declares the argument types; the wrappers take and return numpy arrays.
"""

from __future__ import annotations

import ctypes
import os
from ctypes import POINTER, c_double, c_int

import numpy as np
from _cbuild import build_library

Array = np.ndarray
DP = POINTER(c_double)
IP = POINTER(c_int)

SOURCES = ("ts_swivel.c",)


class SwivelGeometry(ctypes.Structure):
    _fields_ = [
        ("L1", c_double),
        ("L2", c_double),
        ("Q0", c_double * 9),
        ("q_min", c_double * 7),
        ("q_max", c_double * 7),
        ("q_home", c_double * 7),
        ("reach_min", c_double),
        ("reach_max", c_double),
    ]


class Accelerometer(ctypes.Structure):
    _fields_ = [("noise_std", c_double), ("bias", c_double), ("g", c_double)]


def ptr(a: Array) -> ctypes._Pointer[c_double]:
    """Pointer to a float64 C-contiguous array's data (the caller keeps `a` alive)."""
    assert a.dtype == np.float64 and a.flags.c_contiguous
    return a.ctypes.data_as(DP)


def f64(x: object, n: int | None = None) -> Array:
    a = np.ascontiguousarray(np.asarray(x, dtype=float).ravel())
    assert n is None or a.size == n
    return a


_SIGNATURES: dict[str, tuple[object, list[object]]] = {
    "ts_swivel_geometry_init": (None, [POINTER(SwivelGeometry), c_double, c_double, DP, DP, DP, DP]),
    "ts_swivel_distance": (c_double, [POINTER(SwivelGeometry), c_double]),
    "ts_swivel_forward": (None, [POINTER(SwivelGeometry), DP, DP, DP, DP]),
    "ts_swivel_angle": (c_int, [DP, DP, DP]),
    "ts_swivel_solve": (c_int, [POINTER(SwivelGeometry), DP, DP, c_double, DP, c_int, DP, DP, DP]),
    "ts_accel_read": (c_double, [POINTER(Accelerometer), c_double, c_double]),
    "ts_accel_swivel": (c_double, [POINTER(Accelerometer), c_double]),
}


class Kernels:
    """The compiled kernels and numpy-level wrappers around them."""

    def __init__(self, lib: ctypes.CDLL) -> None:
        self.lib = lib
        for name, (res, args) in _SIGNATURES.items():
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.restype, fn.argtypes = res, args

    # -- swivel ------------------------------------------------------------------------------
    def swivel_geometry(self, g: object) -> SwivelGeometry:
        """The C geometry of a `telesar.kinematics.swivel.ArmGeometry`."""
        out = SwivelGeometry()
        parts = [f64(g.Q0, 9), f64(g.q_min, 7), f64(g.q_max, 7), f64(g.q_home, 7)]  # type: ignore[attr-defined]
        self.lib.ts_swivel_geometry_init(ctypes.byref(out), g.L1, g.L2, *map(ptr, parts))  # type: ignore[attr-defined]
        return out

    def swivel_forward(self, geom: SwivelGeometry, q: Array) -> tuple[Array, Array, Array]:
        P, R, E = np.empty(3), np.empty(9), np.empty(3)
        self.lib.ts_swivel_forward(ctypes.byref(geom), ptr(f64(q, 7)), ptr(P), ptr(R), ptr(E))
        return P, R.reshape(3, 3), E

    def swivel_angle(self, P: Array, E: Array) -> tuple[int, float]:
        phi = c_double(0.0)
        code = self.lib.ts_swivel_angle(ptr(f64(P, 3)), ptr(f64(E, 3)), ctypes.byref(phi))
        return code, phi.value

    def swivel_solve(
        self,
        geom: SwivelGeometry,
        P: Array,
        R: Array,
        phi: float,
        q_ref: Array | None = None,
        check_limits: bool = True,
    ) -> tuple[int, Array, Array, Array]:
        """(code, q, E, candidates): q and E are NaN unless code == 0."""
        q, E, cand = np.full(7, np.nan), np.full(3, np.nan), np.full(14, np.nan)
        ref = None if q_ref is None else f64(q_ref, 7)
        code = self.lib.ts_swivel_solve(
            ctypes.byref(geom),
            ptr(f64(P, 3)),
            ptr(f64(R, 9)),
            float(phi),
            None if ref is None else ptr(ref),
            int(check_limits),
            ptr(q),
            ptr(E),
            ptr(cand),
        )
        return code, q, E, cand.reshape(2, 7)

    def accelerometer(self, noise_std: float, bias: float, g: float) -> Accelerometer:
        return Accelerometer(noise_std, bias, g)


def load(out_dir: str | os.PathLike[str], sources: tuple[str, ...] = SOURCES) -> Kernels:
    """Compile `sources` (engine csrc names) into `out_dir` and bind them."""
    return Kernels(build_library(sources, out_dir, name="ts_kernels"))
