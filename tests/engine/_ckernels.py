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

SOURCES = ("ts_swivel.c", "ts_safety.c", "ts_sensors.c", "ts_rotation.c", "ts_operator.c")
MAX_JOINTS = 8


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


class SafetyParams(ctypes.Structure):
    _fields_ = [
        ("n", c_int),
        ("dt", c_double),
        *(
            (name, c_double * MAX_JOINTS)
            for name in ("lo", "hi", "speed", "tau", "k_wall", "d_wall", "d_speed")
        ),
    ]


class SafetyState(ctypes.Structure):
    _fields_ = [("pinned", ctypes.c_int64 * MAX_JOINTS), ("tick", ctypes.c_int64), ("saturated", c_int)]


class EncoderParams(ctypes.Structure):
    _fields_ = [("n", c_int), ("resolution", c_double * MAX_JOINTS)]


class LowPassParams(ctypes.Structure):
    _fields_ = [("n", c_int), ("alpha", c_double)]


class LowPassState(ctypes.Structure):
    _fields_ = [("y", c_double * 8), ("primed", c_int)]


class FTCalibration(ctypes.Structure):
    _fields_ = [("mass", c_double), ("com_local", c_double * 3), ("gravity", c_double * 3)]


class WristFTParams(ctypes.Structure):
    _fields_ = [("calibration", FTCalibration), ("noise", c_double * 6), ("filter", LowPassParams)]


class WristFTState(ctypes.Structure):
    _fields_ = [("filter", LowPassState), ("last_true", c_double * 6)]


class OperatorParams(ctypes.Structure):
    _fields_ = [(name, c_double) for name in ("K", "B", "K_rot", "B_rot", "omega", "dt", "max_speed")]


class OperatorState(ctypes.Structure):
    _fields_ = [
        ("goal_p", c_double * 3),
        ("goal_R", c_double * 9),
        ("goal_swivel", c_double),
        ("p", c_double * 3),
        ("R", c_double * 9),
        ("v", c_double * 3),
        ("w", c_double * 3),
        ("swivel", c_double),
        ("swivel_rate", c_double),
        ("scripted", c_int),
        ("engaged", c_int),
    ]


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
    "ts_safety_params_init": (c_int, [POINTER(SafetyParams), c_int, c_double, DP, DP, DP, DP, DP]),
    "ts_safety_reset": (None, [POINTER(SafetyState)]),
    "ts_safety_shape": (None, [POINTER(SafetyState), POINTER(SafetyParams), DP, DP, DP, DP]),
    "ts_safety_energy_due": (c_int, [POINTER(SafetyState)]),
    "ts_safety_check": (c_int, [POINTER(SafetyState), POINTER(SafetyParams), DP, DP, IP, DP]),
    "ts_kinetic_energy": (c_double, [c_int, DP, DP]),
    "ts_py_sum": (c_double, [c_int, DP]),
    "ts_state_ok": (c_int, [c_int, DP, c_int, DP, c_int]),
    "ts_runaway": (c_int, [c_int, DP, c_double, IP, DP]),
    "ts_encoders_init": (c_int, [POINTER(EncoderParams), c_int, c_double, DP]),
    "ts_encoders_read": (None, [POINTER(EncoderParams), DP, DP]),
    "ts_lowpass_alpha": (c_double, [c_double, c_double]),
    "ts_lowpass_reset": (None, [POINTER(LowPassState)]),
    "ts_lowpass_step": (None, [POINTER(LowPassState), POINTER(LowPassParams), DP, DP]),
    "ts_ft_external_wrench": (None, [POINTER(FTCalibration), DP, DP, DP, DP, DP, DP, DP]),
    "ts_wrist_ft_init": (None, [POINTER(WristFTParams), POINTER(FTCalibration), DP, c_double]),
    "ts_wrist_ft_read": (
        None,
        [POINTER(WristFTState), POINTER(WristFTParams), DP, DP, DP, DP, DP, DP, DP, DP],
    ),
    "ts_log3": (None, [DP, DP]),
    "ts_exp3": (None, [DP, DP]),
    "ts_operator_params_init": (None, [POINTER(OperatorParams), *[c_double] * 6]),
    "ts_operator_advance": (None, [POINTER(OperatorState), POINTER(OperatorParams)]),
    "ts_operator_wrench": (None, [POINTER(OperatorState), POINTER(OperatorParams), DP, DP, DP, DP]),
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

    # -- safety ------------------------------------------------------------------------------
    def safety_params(self, layer: object, mass_diag: Array) -> SafetyParams:
        """The C parameters of a `telesar.sim.safety.SafetyLayer` (mass_diag: diag M(q_home))."""
        lim = layer.limits  # type: ignore[attr-defined]
        p = SafetyParams()
        n = lim.tau.size
        arrays = [f64(a, n) for a in (lim.q_min, lim.q_max, lim.speed, lim.tau, mass_diag)]
        assert self.lib.ts_safety_params_init(ctypes.byref(p), n, layer.dt, *map(ptr, arrays)) == 0  # type: ignore[attr-defined]
        return p

    def safety_shape(
        self, state: SafetyState, params: SafetyParams, q: Array, qd: Array, tau: Array
    ) -> Array:
        out = np.empty(params.n)
        self.lib.ts_safety_shape(
            ctypes.byref(state), ctypes.byref(params), ptr(f64(q)), ptr(f64(qd)), ptr(f64(tau)), ptr(out)
        )
        return out

    def safety_check(
        self, state: SafetyState, params: SafetyParams, qd: Array, M: Array | None
    ) -> tuple[int, int, float]:
        joint, value = c_int(-1), c_double(np.nan)
        Mp = None if M is None else ptr(f64(M))
        code = self.lib.ts_safety_check(
            ctypes.byref(state),
            ctypes.byref(params),
            ptr(f64(qd)),
            Mp,
            ctypes.byref(joint),
            ctypes.byref(value),
        )
        return code, joint.value, value.value

    # -- sensors -----------------------------------------------------------------------------
    def ft_calibration(self, binding: object) -> FTCalibration:
        """The tool compensation of a `telesar.sim.world.ArmBinding`."""
        c = binding.calibration  # type: ignore[attr-defined]
        return FTCalibration(c.mass, (c_double * 3)(*c.com_local), (c_double * 3)(*binding.gravity))  # type: ignore[attr-defined]

    @staticmethod
    def ft_inputs(binding: object) -> list[Array]:
        """The MuJoCo arrays `ts_ft_external_wrench` reads, copied from a binding's world."""
        b: object = binding
        d = b.world.data  # type: ignore[attr-defined]
        fa, ta = b.ft_force_adr, b.ft_torque_adr  # type: ignore[attr-defined]
        site, body = b.ft_site, b.ft_body  # type: ignore[attr-defined]
        return [
            f64(d.site_xmat[site]),
            f64(d.sensordata[fa : fa + 3]),
            f64(d.sensordata[ta : ta + 3]),
            f64(d.xmat[body]),
            f64(d.xpos[body]),
            f64(d.site_xpos[site]),
        ]

    def ft_external_wrench(self, cal: FTCalibration, inputs: list[Array]) -> Array:
        out = np.empty(6)
        self.lib.ts_ft_external_wrench(ctypes.byref(cal), *map(ptr, inputs), ptr(out))
        return out

    # -- rotations and operator ---------------------------------------------------------------
    def log3(self, R: Array) -> Array:
        out = np.empty(3)
        self.lib.ts_log3(ptr(f64(R, 9)), ptr(out))
        return out

    def exp3(self, w: Array) -> Array:
        out = np.empty(9)
        self.lib.ts_exp3(ptr(f64(w, 3)), ptr(out))
        return out.reshape(3, 3)

    @staticmethod
    def operator_state(op: object) -> OperatorState:
        """The C state of a `telesar.sim.operator.Operator`."""
        s = OperatorState()
        for name in ("goal_p", "goal_R", "p", "R", "v", "w"):
            a = f64(getattr(op, name))
            getattr(s, name)[:] = a.tolist()
        s.goal_swivel, s.swivel, s.swivel_rate = op.goal_swivel, op.swivel, op.swivel_rate  # type: ignore[attr-defined]
        s.scripted, s.engaged = int(op.scripted), int(op.engaged)  # type: ignore[attr-defined]
        return s

    def operator_params(self, op: object) -> OperatorParams:
        p = OperatorParams()
        h = op.hand  # type: ignore[attr-defined]
        self.lib.ts_operator_params_init(ctypes.byref(p), h.K, h.B, h.K_rot, h.B_rot, 1.0, op.dt)  # type: ignore[attr-defined]
        p.omega = float(op.omega)  # type: ignore[attr-defined]
        p.max_speed = float(op.max_speed)  # type: ignore[attr-defined]
        return p

    def accelerometer(self, noise_std: float, bias: float, g: float) -> Accelerometer:
        return Accelerometer(noise_std, bias, g)


def load(out_dir: str | os.PathLike[str], sources: tuple[str, ...] = SOURCES) -> Kernels:
    """Compile `sources` (engine csrc names) into `out_dir` and bind them."""
    return Kernels(build_library(sources, out_dir, name="ts_kernels"))
