"""The C kernels against their Python reference, on random in-range inputs and edge cases.

Each kernel of backend/telesar/engine/csrc is compiled with the engine's flags into a
temporary library and called through ctypes. The Python code is the reference; the ports
follow its operation order (and numpy's rounding where it uses numpy), so most comparisons
are exact, and none is looser than 1e-12 relative.
"""

from __future__ import annotations

import copy
import ctypes
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from _cbuild import CSRC, build_library, compiler
from _ckernels import (
    DP,
    SOURCES,
    EncoderParams,
    Kernels,
    LowPassParams,
    LowPassState,
    OperatorState,
    SafetyState,
    WristFTParams,
    WristFTState,
    f64,
    load,
    ptr,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from telesar.arms.model import ArmModel
from telesar.arms.rotation import exp3
from telesar.errors import UnreachableError
from telesar.kinematics import swivel as sw
from telesar.kinematics.accelerometer import ElbowAccelerometer
from telesar.sim import safety
from telesar.sim.operator import Operator
from telesar.sim.rig import ENCODER_COUNTS, MASTER_RATIOS, SLAVE_RATIOS
from telesar.sim.safety import SafetyLayer
from telesar.sim.sensors import LowPass, WristFT
from telesar.sim.session import Session, SessionConfig

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc) on this machine")

_FINITE = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@pytest.fixture(scope="module")
def k(tmp_path_factory: pytest.TempPathFactory) -> Kernels:
    return load(tmp_path_factory.mktemp("ckernels"))


@pytest.fixture(scope="module")
def numeric(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """ts_numeric.h's inline helpers, exported by a small shim."""
    d = tmp_path_factory.mktemp("numeric")
    shim = Path(d) / "shim.c"
    shim.write_text(
        '#include "ts_numeric.h"\n'
        "double shim_hypot(double x, double y) { return ts_py_hypot(x, y); }\n"
        "double shim_mod(double x, double y) { return ts_py_mod(x, y); }\n"
        "double shim_wrap(double a) { return ts_wrap(a); }\n"
        "double shim_dot3(const double *a, const double *b) { return ts_dot3(a, b); }\n"
        "double shim_rowdot3(const double *a, const double *x) { return ts_rowdot3(a, x); }\n"
    )
    lib = build_library([shim], d, name="numeric")
    for name in ("shim_hypot", "shim_mod", "shim_wrap", "shim_dot3", "shim_rowdot3"):
        fn = getattr(lib, name)
        fn.restype = ctypes.c_double
        fn.argtypes = {"shim_wrap": [ctypes.c_double], "shim_dot3": [DP, DP], "shim_rowdot3": [DP, DP]}.get(
            name, [ctypes.c_double] * 2
        )
    return lib


def _numpy_rounding_mismatch(numeric: ctypes.CDLL) -> str | None:
    """Where numpy's small products do not round as ts_numeric.h assumes (OpenBLAS's FMA
    kernels), or None."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        A, B, x = rng.standard_normal((3, 3)), rng.standard_normal((3, 3)), rng.standard_normal(3)
        dot = lambda a, b: numeric.shim_dot3(ptr(f64(a)), ptr(f64(b)))  # noqa: E731
        row = lambda a, b: numeric.shim_rowdot3(ptr(f64(a)), ptr(f64(b)))  # noqa: E731
        checks = {
            "x @ y": (x @ A[0], dot(x, A[0])),
            "A.T @ x": ((A.T @ x)[1], dot(A[:, 1], x)),
            "A @ B": ((A @ B)[1, 2], dot(A[1], B[:, 2])),
            "A @ B.T": ((A @ B.T)[2, 0], dot(A[2], B[0])),
            "A.T @ B": ((A.T @ B)[0, 1], dot(A[:, 0], B[:, 1])),
            "A @ x": (A.dot(x)[2], row(A[2], x)),
        }
        for what, (want, got) in checks.items():
            if want != got:
                return what
    return None


@pytest.fixture(scope="module")
def same(numeric: ctypes.CDLL) -> Callable[[object, object], None]:
    """Assert C == Python: bit for bit where numpy rounds as ts_numeric.h assumes, else to
    1e-12 (a CPU without FMA, or another BLAS, rounds numpy's products differently)."""
    if _numpy_rounding_mismatch(numeric) is None:
        return np.testing.assert_array_equal
    return lambda got, want: np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_numpy_rounds_as_assumed(numeric: ctypes.CDLL) -> None:
    what = _numpy_rounding_mismatch(numeric)
    if what is not None:
        pytest.skip(
            f"numpy's BLAS here rounds {what} unlike ts_numeric.h: the kernels agree to 1e-12, not bit for bit"
        )


def test_kernels_compile_without_warnings(tmp_path: Path) -> None:
    strict = ["-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Werror"]
    build_library(SOURCES, tmp_path, name="strict", extra_flags=strict)


# -- Python float arithmetic ---------------------------------------------------------------


def test_hypot_is_cpythons(numeric: ctypes.CDLL) -> None:
    rng = np.random.default_rng(1)
    scale = 10.0 ** rng.integers(-300, 300, (20000, 1))
    xy = rng.standard_normal((20000, 2)) * scale
    xy[::7, 1] = xy[::7, 0] * (1 + 1e-15)  # near-equal legs
    xy[::11, 1] = 0.0
    specials = [(0.0, 0.0), (-0.0, 3.0), (3.0, 4.0), (5e-324, 5e-324), (1e308, 1e308), (2.0**-1070, 1e-310)]
    for x, y in [*map(tuple, xy.tolist()), *specials]:
        assert numeric.shim_hypot(x, y) == math.hypot(x, y), (x, y)


@given(x=_FINITE, y=st.sampled_from([2.0 * math.pi, -2.0 * math.pi, 0.3, 7.0]))
def test_float_modulo_and_wrap(numeric: ctypes.CDLL, x: float, y: float) -> None:
    mod = numeric.shim_mod(x, y)
    assert mod == x % y and math.copysign(1, mod) == math.copysign(1, x % y)
    assert numeric.shim_wrap(x) == sw.wrap(x)


def test_wrap_edges(numeric: ctypes.CDLL) -> None:
    for a in (0.0, -0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 2 * math.pi, 1e-300, 1e6):
        assert numeric.shim_wrap(a) == sw.wrap(a)
        assert math.copysign(1, numeric.shim_wrap(a)) == math.copysign(1, sw.wrap(a))


# -- swivel IK -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def geom() -> sw.ArmGeometry:
    return sw.ArmGeometry.from_mjcf()


def _solve_py(
    g: sw.ArmGeometry, P: np.ndarray, R: np.ndarray, phi: float, ref: np.ndarray | None, check: bool
) -> tuple[tuple[float, ...], tuple[float, float, float]] | None:
    try:
        return sw.solve_unchecked(P, R, phi, None if ref is None else ref.tolist(), check, g)
    except UnreachableError:
        return None


def _compare_solve(
    same: Callable[[object, object], None],
    k: Kernels,
    g: sw.ArmGeometry,
    P: np.ndarray,
    R: np.ndarray,
    phi: float,
    ref: np.ndarray | None,
    check: bool,
) -> int:
    """Assert C == Python for one solve; returns the C code."""
    want = _solve_py(g, P, R, phi, ref, check)
    code, q, E, _ = k.swivel_solve(k.swivel_geometry(g), P, R, phi, ref, check)
    if want is None:
        assert code != 0
    else:
        assert code == 0
        same(q, want[0])
        same(E, want[1])
    return code


def test_geometry_reach(k: Kernels, geom: sw.ArmGeometry) -> None:
    c = k.swivel_geometry(geom)
    assert (c.reach_min, c.reach_max) == geom.reach
    for q4 in np.linspace(-3, 3, 61):
        assert k.lib.ts_swivel_distance(ctypes.byref(c), q4) == geom.distance(float(q4))


def test_forward_matches(same: Callable[[object, object], None], k: Kernels, geom: sw.ArmGeometry) -> None:
    c = k.swivel_geometry(geom)
    rng = np.random.default_rng(2)
    for q in rng.uniform(geom.q_min, geom.q_max, (2000, 7)):
        for want, got in zip(sw.forward(q, geom), k.swivel_forward(c, q), strict=True):
            same(got, want)


def test_swivel_angle_matches(
    same: Callable[[object, object], None], k: Kernels, geom: sw.ArmGeometry
) -> None:
    rng = np.random.default_rng(3)
    for q in rng.uniform(geom.q_min, geom.q_max, (2000, 7)):
        P, _, E = sw.forward(q, geom)
        code, phi = k.swivel_angle(P, E)
        assert code == 0
        same(phi, sw.swivel_angle(P, E))
    assert k.swivel_angle(np.zeros(3), np.ones(3))[0] == 5  # TS_SWIVEL_AT_ORIGIN
    assert k.swivel_angle(np.array([0.0, -0.4, 0.0]), np.ones(3))[0] == 3  # TS_SWIVEL_LATERAL
    # Elbow on the shoulder-wrist line: undefined swivel is 0.
    assert k.swivel_angle(np.array([0.3, 0.0, -0.3]), np.array([0.1, 0.0, -0.1])) == (0, 0.0)


def test_solve_round_trips_match(
    same: Callable[[object, object], None], k: Kernels, geom: sw.ArmGeometry
) -> None:
    """Poses of random in-range arms, perturbed half the time (some become unreachable), random
    swivels and references, with and without the limit check: same code, same bits."""
    rng = np.random.default_rng(4)
    codes = []
    for i in range(6000):
        q = rng.uniform(geom.q_min, geom.q_max)
        P, R, E = sw.forward(q, geom)
        if i % 2:
            P = P + rng.normal(0.0, 0.03, 3)
        phi = sw.swivel_angle(P, E) if i % 5 == 0 else rng.uniform(-math.pi, math.pi)
        ref = None if i % 3 == 0 else rng.uniform(geom.q_min, geom.q_max)
        codes.append(_compare_solve(same, k, geom, P, R, phi, ref, check=bool(i % 4)))
    assert {0, 1, 4} <= set(codes)  # solved, too far, outside the ranges all covered


@settings(max_examples=300, deadline=None)
@given(
    q01=st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7),
    phi=st.floats(-math.pi, math.pi),
    check=st.booleans(),
    use_ref=st.booleans(),
)
def test_solve_matches_hypothesis(
    same: Callable[[object, object], None],
    numeric: ctypes.CDLL,
    k: Kernels,
    geom: sw.ArmGeometry,
    q01: list[float],
    phi: float,
    check: bool,
    use_ref: bool,
) -> None:
    # Hypothesis seeks the edges: joints exactly at their limits (where rounding decides
    # whether the check passes) and singular arms (where it moves the solution along the
    # singular direction). Those are bit for bit or nothing: with numpy rounding otherwise
    # than ts_numeric.h (OpenBLAS's FMA kernels on this CPU) they are not comparable, as
    # in test_solve_edge_cases; test_solve_round_trips_match still compares 6000 random
    # solves to 1e-12 there.
    if (what := _numpy_rounding_mismatch(numeric)) is not None:
        pytest.skip(f"edge poses amplify last bits, and numpy rounds {what} unlike ts_numeric.h here")
    g = geom
    q = g.q_min + (np.asarray(q01) + 1.0) / 2.0 * (g.q_max - g.q_min)
    P, R, _ = sw.forward(q, g)
    _compare_solve(same, k, g, P, R, phi, np.roll(q, 1) if use_ref else None, check)


def test_solve_edge_cases(
    same: Callable[[object, object], None],
    numeric: ctypes.CDLL,
    k: Kernels,
    geom: sw.ArmGeometry,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    if (what := _numpy_rounding_mismatch(numeric)) is not None:
        pytest.skip(f"singular poses amplify last bits, and numpy rounds {what} unlike ts_numeric.h here")
    g = geom
    home_P, home_R, _ = sw.forward(g.q_home, g)
    reach_min, reach_max = g.reach
    n = home_P / np.linalg.norm(home_P)
    rng = np.random.default_rng(5)
    cases = [
        (n * (reach_max + 1e-3), "far"),
        (n * (reach_min - 1e-3), "close"),
        (n * reach_max, "boundary (straight arm)"),
        (n * (reach_max + 0.5e-12), "within the reach tolerance"),
        (n * reach_min, "boundary (folded)"),
        (np.array([0.0, -0.4, 0.0]), "lateral"),
        (np.array([1e-10, -0.4, 0.0]), "nearly lateral"),
        (np.array([0.0, 0.0, -0.4]), "straight down (shoulder singular)"),
    ]
    for P, _why in cases:
        for check in (True, False):
            for phi in (0.0, 0.5, -2.0, math.pi):
                _compare_solve(same, k, g, P, home_R, phi, None, check)
    # Straight arm and wrist at |q6| = 90 deg: the ill-conditioned branches (matrix code).
    for q6 in (math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-4):
        for _ in range(50):
            q = rng.uniform(g.q_min, g.q_max)
            q[3] = 0.0 if rng.random() < 0.5 else q[3]
            q[5] = q6
            P, R, E = sw.forward(q, g)
            _compare_solve(same, k, g, P, R, sw.swivel_angle(P, E), q, check=False)
    # A reference half-way between the two shoulder branches: a tie, decided by the matrix code.
    matrix_calls = []
    branch_array = sw._branch_array
    monkeypatch.setattr(sw, "_branch_array", lambda *a: matrix_calls.append(1) or branch_array(*a))
    ties = 0
    for q in rng.uniform(g.q_min, g.q_max, (40, 7)):
        P, R, E = sw.forward(q, g)
        phi = sw.swivel_angle(P, E)
        A, _ = sw.solve_unchecked(P, R, phi, None, False, g)
        flip = [A[0] + math.pi, math.pi - A[1], *A[2:]]
        B, _ = sw.solve_unchecked(P, R, phi, flip, False, g)
        if abs(sw.wrap(B[0] - A[0])) < 1.0:
            continue  # the other branch was not chosen
        mid = np.array(A) + np.array([sw.wrap(b - a) for a, b in zip(A, B, strict=True)]) / 2
        before = len(matrix_calls)
        _compare_solve(same, k, g, P, R, phi, mid, check=False)
        ties += len(matrix_calls) - before == 2  # both branches recomputed
    assert ties >= 10


def test_solve_limit_failure_reports_both_branches(k: Kernels, geom: sw.ArmGeometry) -> None:
    g = geom
    # phi > 0 swings the elbow to +y, beyond J2's 0 deg stop: no branch inside the ranges.
    P, R, _ = sw.forward(g.q_home, g)
    with pytest.raises(UnreachableError, match="no joint solution"):
        sw.solve_unchecked(P, R, 1.0, None, True, g)
    code, q, _, cand = k.swivel_solve(k.swivel_geometry(g), P, R, 1.0, None, True)
    assert code == 4 and np.isnan(q).all()  # TS_SWIVEL_LIMITS; q left unchanged
    want, _ = sw.solve_unchecked(P, R, 1.0, None, False, g)
    assert any(np.array_equal(c, want) for c in cand)


# -- accelerometer -------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    phi=st.floats(-10.0, 10.0),
    noise=st.floats(0.0, 5.0),
    bias=st.floats(-3.0, 3.0),
    gravity=st.floats(5.0, 15.0),
    z=st.floats(-4.0, 4.0),
)
def test_accelerometer_matches(
    k: Kernels, phi: float, noise: float, bias: float, gravity: float, z: float
) -> None:
    rng = _FixedNormal(z)
    py = ElbowAccelerometer(noise_std=noise, bias=bias, g=gravity, rng=rng)  # type: ignore[arg-type]
    c = k.accelerometer(noise, bias, gravity)
    a = py.read(phi)
    assert k.lib.ts_accel_read(ctypes.byref(c), phi, z) == a
    assert k.lib.ts_accel_swivel(ctypes.byref(c), a) == py.swivel(a)
    assert k.lib.ts_accel_swivel(ctypes.byref(c), 3 * gravity) == py.swivel(3 * gravity) == math.pi / 2


class _FixedNormal:
    """A stand-in generator whose standard normal draw is a given number."""

    def __init__(self, z: float) -> None:
        self.z = z

    def standard_normal(self) -> float:
        return self.z


def test_accelerometer_clips_at_full_scale(k: Kernels) -> None:
    c = k.accelerometer(0.0, 30.0, 9.81)
    assert k.lib.ts_accel_read(ctypes.byref(c), 1.0, 0.0) == 2.0 * 9.81
    c = k.accelerometer(0.0, -30.0, 9.81)
    assert k.lib.ts_accel_read(ctypes.byref(c), 1.0, 0.0) == -2.0 * 9.81


def test_f64_helper() -> None:
    a = f64([[1, 2], [3, 4]], 4)
    assert ptr(a) is not None and a.flags.c_contiguous


# -- safety layer ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def session() -> Session:
    return Session(SessionConfig(scenario="telesar"))


def _fresh(layer: SafetyLayer, q_home: np.ndarray) -> SafetyLayer:
    return SafetyLayer(layer.arm, layer.limits, q_home, layer.dt)


def _sides(session: Session) -> list[tuple[SafetyLayer, np.ndarray]]:
    return [
        (layer, side.home_q)
        for layer, side in zip(session.safety, (session.rig.master, session.rig.slave), strict=True)
    ]


def _reason(layer: SafetyLayer, code: int, joint: int, value: float) -> str | None:
    """The Python message rebuilt from the C result (what the engine's caller will do)."""
    name = layer.arm.spec.name
    if code == 1:
        return f"{name} {layer.arm.joint_names[joint]}: torque pinned at its {value:g} N m limit for > {safety.SATURATION_TIME:g} s"
    if code == 2:
        return f"{name}: kinetic energy {value:.1f} J > {safety.ENERGY_LIMIT:g} J"
    assert code == 0
    return None


def test_safety_constants_and_params(k: Kernels, session: Session) -> None:
    assert k.lib.ts_kinetic_energy is not None
    for layer, home in _sides(session):
        p = k.safety_params(layer, np.diag(layer.arm.mass_matrix(home)))
        layer._prepare()
        n = p.n
        lo, hi, speed, tau, kw, dw, dv = (np.array(c) for c in zip(*layer._joints, strict=True))
        for name, want in (
            ("lo", lo),
            ("hi", hi),
            ("speed", speed),
            ("tau", tau),
            ("k_wall", kw),
            ("d_wall", dw),
            ("d_speed", dv),
        ):
            np.testing.assert_array_equal(np.array(getattr(p, name)[:n]), want, err_msg=name)
        np.testing.assert_array_equal(np.array(p.k_wall[:n]), layer.k_wall)
        np.testing.assert_array_equal(np.array(p.d_wall[:n]), layer.d_wall)
    assert np.isinf(session.safety[1].limits.q_min).any()  # full-turn joints: no wall


def _run_safety(
    k: Kernels, layer: SafetyLayer, home: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray
) -> int:
    """Shape and check a sequence of ticks in both; assert equal; return the C trip tick or -1."""
    py = _fresh(layer, home)
    p = k.safety_params(layer, np.diag(layer.arm.mass_matrix(home)))
    s = SafetyState()
    k.lib.ts_safety_reset(ctypes.byref(s))
    for t in range(len(q)):
        want = py.shape(q[t], qd[t], tau[t])
        got = k.safety_shape(s, p, q[t], qd[t], tau[t])
        np.testing.assert_array_equal(got, want)
        assert bool(s.saturated) == py.saturated
        np.testing.assert_array_equal(np.array(s.pinned[: p.n]), py.pinned)
        due = bool(k.lib.ts_safety_energy_due(ctypes.byref(s)))
        M = layer.arm.mass_matrix(q[t]) if due else None
        reason = py.check(q[t], qd[t])
        code, joint, value = k.safety_check(s, p, qd[t], M)
        assert _reason(layer, code, joint, value) == reason
        if code == 2:
            energy = 0.5 * float(qd[t] @ layer.arm.mass_matrix(q[t]) @ qd[t])
            assert value == pytest.approx(energy, rel=1e-14, abs=0)
        if code:
            return t
    return -1


def test_safety_shape_and_check_match_on_random_ticks(k: Kernels, session: Session) -> None:
    rng = np.random.default_rng(7)
    for layer, home in _sides(session):
        lim, n = layer.limits, layer.limits.tau.size
        lo = np.where(np.isfinite(lim.q_min), lim.q_min, -math.pi) - 0.2
        hi = np.where(np.isfinite(lim.q_max), lim.q_max, math.pi) + 0.2
        T = 600
        q = rng.uniform(lo, hi, (T, n))
        q[::3] = np.clip(q[::3], lim.q_min - 0.01, lim.q_min + 0.1)  # often inside the lower walls
        q[1::5] = np.clip(q[1::5], lim.q_max - 0.1, lim.q_max + 0.01)
        qd = rng.uniform(-2.0, 2.0, (T, n)) * lim.speed
        qd[::4] *= 0.1
        tau = rng.uniform(-1.5, 1.5, (T, n)) * lim.tau
        tau[::7] = np.sign(tau[::7]) * lim.tau  # exactly at the limit: pinned, saturated
        tau[::11] = 0.0
        _run_safety(k, layer, home, q, qd, tau)


def test_safety_watchdogs_trip_alike(k: Kernels, session: Session) -> None:
    for layer, home in _sides(session):
        n, T = layer.limits.tau.size, 1100
        q = np.tile(home, (T, 1))
        # A law pinned at +limit on one joint: trips after SATURATION_TIME.
        tau = np.zeros((T, n))
        tau[:, 1] = 2 * layer.limits.tau[1]
        assert _run_safety(k, layer, home, q, np.zeros((T, n)), tau) == 1000  # 1001 ticks x 1 ms > 1 s
        # Runaway: a high speed on the first joint trips the energy check at the 10th tick.
        qd = np.zeros((T, n))
        qd[:, 0] = 30.0
        assert _run_safety(k, layer, home, q, qd, np.zeros((T, n))) == 9


def test_state_guards_match(k: Kernels) -> None:
    rng = np.random.default_rng(8)
    for _ in range(500):
        qpos, qvel = rng.normal(0, 5, 14), rng.normal(0, 30, 13)
        if rng.random() < 0.3:
            (qpos if rng.random() < 0.5 else qvel)[rng.integers(13)] = rng.choice([np.nan, np.inf, -np.inf])
        warn = int(rng.random() < 0.1)
        want = warn == 0 and math.isfinite(sum(qpos.tolist()) + sum(qvel.tolist()))
        got = k.lib.ts_state_ok(14, ptr(qpos), 13, ptr(qvel), warn)
        assert bool(got) == want
        assert k.lib.ts_py_sum(14, ptr(qpos)) == sum(qpos.tolist()) or not np.isfinite(qpos).all()
        speed = qvel[:7]
        joint, top = ctypes.c_int(-1), ctypes.c_double(0.0)
        if np.isfinite(speed).all():
            tripped = k.lib.ts_runaway(7, ptr(speed), 20.0, ctypes.byref(joint), ctypes.byref(top))
            want_top = max(map(abs, speed.tolist()))
            assert bool(tripped) == (want_top > 20.0)
            if tripped:
                assert (joint.value, top.value) == (int(np.argmax(np.abs(speed))), want_top)
    huge = np.full(3, 1e308)
    assert not k.lib.ts_state_ok(3, ptr(huge), 0, ptr(huge), 0)  # the sum overflows, as in Python


# -- sensors -------------------------------------------------------------------------------


def test_encoders_match(k: Kernels, session: Session) -> None:
    rng = np.random.default_rng(9)
    for side, all_ratios in ((session.rig.master, MASTER_RATIOS), (session.rig.slave, SLAVE_RATIOS)):
        enc = side.encoders
        n = enc.resolution.size
        names = ArmModel.all_joint_names(side.spec)
        ratios = np.array([all_ratios[names.index(j)] for j in side.model.joint_names])
        p = EncoderParams()
        assert k.lib.ts_encoders_init(ctypes.byref(p), n, ENCODER_COUNTS, ptr(f64(ratios))) == 0
        np.testing.assert_array_equal(np.array(p.resolution[:n]), enc.resolution)
        q = rng.uniform(-math.pi, math.pi, (2000, n))
        q[::5] = np.round(q[::5] / enc.resolution) * enc.resolution  # on a count
        q[1::5] = (np.floor(q[1::5] / enc.resolution) + 0.5) * enc.resolution  # half a count
        out = np.empty(n)
        for qi in q:
            k.lib.ts_encoders_read(ctypes.byref(p), ptr(f64(qi)), ptr(out))
            np.testing.assert_array_equal(out, np.rint(qi / enc.resolution) * enc.resolution)


def test_lowpass_alpha_and_steps(k: Kernels) -> None:
    for fc in (0.0, -1.0, 1.0, 10.0, 30.0, 100.0, 250.0, 499.0):
        for dt in (0.001, 0.0005, 0.002):
            # numpy's exp is not the C library's: alpha agrees to an ulp or two of exp (the engine
            # takes LowPass.alpha from Python where bits matter).
            assert k.lib.ts_lowpass_alpha(fc, dt) == pytest.approx(LowPass(fc, dt, 1).alpha, rel=1e-15, abs=0)
    rng = np.random.default_rng(10)
    for fc in (0.0, 100.0, 5.0):
        py = LowPass(fc, 0.001, 6)
        p, s = LowPassParams(6, float(py.alpha)), LowPassState()
        k.lib.ts_lowpass_reset(ctypes.byref(s))
        out = np.empty(6)
        for t in range(300):
            if t == 150:  # a reset re-primes on the next sample
                py.reset()
                k.lib.ts_lowpass_reset(ctypes.byref(s))
            x = rng.normal(0, 10, 6)
            k.lib.ts_lowpass_step(ctypes.byref(s), ctypes.byref(p), ptr(x), ptr(out))
            np.testing.assert_array_equal(out, py(x))


def test_external_wrench_matches_on_random_poses(
    same: Callable[[object, object], None], k: Kernels, session: Session
) -> None:
    """Random rotations and readings: the tool compensation and numpy's product rounding."""
    rng = np.random.default_rng(11)
    b = session.rig.slave.binding
    cal = k.ft_calibration(b)
    for _ in range(2000):
        R1, R2 = (exp3(rng.normal(0, 2, 3)) for _ in range(2))
        f, t, xb, xs = (rng.normal(0, 20, 3) for _ in range(4))
        inputs = [f64(R1), f, t, f64(R2), xb, xs]
        # The reference on these inputs: external_wrench with the same arrays in place.
        want = _external_wrench_py(b, R1, f, t, R2, xb, xs)
        same(k.ft_external_wrench(cal, inputs), want)


def _external_wrench_py(b: object, R1, f, t, R2, xb, xs) -> np.ndarray:  # type: ignore[no-untyped-def]
    """ArmBinding.external_wrench on given sensor/body poses (writes them into a copy's arrays)."""
    fake = copy.copy(b)
    fa, ta = b.ft_force_adr, b.ft_torque_adr  # type: ignore[attr-defined]
    sd = np.zeros(max(fa, ta) + 3)
    sd[fa : fa + 3], sd[ta : ta + 3] = f, t
    n_sites = b.ft_site + 1  # type: ignore[attr-defined]
    n_bodies = b.ft_body + 1  # type: ignore[attr-defined]
    site_xmat, site_xpos = np.zeros((n_sites, 9)), np.zeros((n_sites, 3))
    xmat, xpos = np.zeros((n_bodies, 9)), np.zeros((n_bodies, 3))
    site_xmat[-1], site_xpos[-1], xmat[-1], xpos[-1] = R1.ravel(), xs, R2.ravel(), xb
    fake._sensordata, fake._site_xmat, fake._site_xpos, fake._xmat, fake._xpos = (
        sd,
        site_xmat,
        site_xpos,
        xmat,
        xpos,
    )
    return fake.external_wrench()


def test_wrist_ft_matches_along_a_session(same: Callable[[object, object], None], k: Kernels) -> None:
    """WristFT.read (noise, filter) against the C sensor on the live MuJoCo data of a running
    session, both arms, with noise drawn once and given to both."""
    s = Session(SessionConfig(scenario="telesar", ft_noise=(0.5, 0.02), seed=3))
    p0, R0 = s.operator.p.copy(), s.operator.R.copy()
    rng = np.random.default_rng(12)
    sensors = []
    for side in (s.rig.master, s.rig.slave):
        ft = side.ft
        p = WristFTParams()
        k.lib.ts_wrist_ft_init(
            ctypes.byref(p),
            ctypes.byref(k.ft_calibration(side.binding)),
            ptr(f64(ft.noise)),
            float(ft.filter.alpha),
        )
        st_ = WristFTState()
        py = WristFT(side.binding, _FixedNormals(), cutoff_hz=100.0, noise_force=0.5, noise_torque=0.02)  # type: ignore[arg-type]
        sensors.append((side, p, st_, py))
    out = np.empty(6)
    for t in range(400):
        s.operator.set_target(
            p0 + 0.05 * np.array([math.sin(t / 50), 0.0, math.cos(t / 70) - 1]),
            R0,
            np.zeros(3),
            np.zeros(3),
            s.operator.swivel,
        )
        s.step(1)
        for side, p, st_, py in sensors:
            z = rng.standard_normal(6)
            py.rng.z = z
            want = py.read()
            k.lib.ts_wrist_ft_read(
                ctypes.byref(st_), ctypes.byref(p), *map(ptr, k.ft_inputs(side.binding)), ptr(z), ptr(out)
            )
            same(out, want)
            same(np.array(st_.last_true), py.last_true)
    assert np.abs(sensors[1][3].last_true).max() > 0.1  # a real load was measured


class _FixedNormals:
    """A stand-in generator whose normal(0, 1, 6) draw is `z`."""

    z = np.zeros(6)

    def normal(self, loc: float, scale: float, size: int) -> np.ndarray:
        assert (loc, scale, size) == (0.0, 1.0, 6)
        return self.z


# -- rotations (pin.log3 / pin.exp3) ---------------------------------------------------------


def _rotations(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Random rotations plus the hard ones: identity, tiny, near pi and at pi, about random
    and coordinate axes, and slightly non-orthonormal matrices (log3 re-orthonormalises)."""
    out = [np.eye(3)]
    for _ in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        for angle in (
            rng.uniform(0, math.pi),
            10.0 ** rng.uniform(-9, -2),
            math.pi - 10.0 ** rng.uniform(-9, -2),
        ):
            out.append(pin.exp3(axis * angle))
        out.append(pin.exp3(axis * rng.uniform(0, math.pi)) + rng.normal(0, 1e-9, (3, 3)))
    for i in range(3):
        e = np.zeros(3)
        e[i] = math.pi
        out.append(pin.exp3(e))
        out.append(pin.exp3(-e))
    return out


def test_taylor_precisions_are_pows() -> None:
    """ts_rotation.c's literals of Pinocchio's TaylorSeriesExpansion precisions."""
    src = (CSRC / "ts_rotation.c").read_text()
    for degree in (2, 3):
        literal = re.search(rf"#define PRECISION_{degree} (\S+)", src)
        assert literal is not None
        assert float.fromhex(literal.group(1)) == math.pow(sys.float_info.epsilon, 1.0 / (degree + 1))


def test_log3_matches_pinocchio(k: Kernels) -> None:
    rng = np.random.default_rng(13)
    worst = 0.0
    for R in _rotations(rng, 2000):
        want, got = pin.log3(R), k.log3(R)
        worst = max(worst, float(np.max(np.abs(got - want))))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, float(np.linalg.norm(want))))
    assert worst == 0.0


def test_exp3_matches_pinocchio(k: Kernels) -> None:
    rng = np.random.default_rng(14)
    vs = [rng.normal(0, s, 3) for s in (1e-12, 1e-6, 1e-4, 1e-3, 0.1, 1.0, 3.0) for _ in range(400)]
    for v in [np.zeros(3), *vs]:
        np.testing.assert_array_equal(k.exp3(v), pin.exp3(v))


# -- operator --------------------------------------------------------------------------------


def _assert_operator_equal(same: Callable[[object, object], None], s: OperatorState, op: Operator) -> None:
    for name in ("goal_p", "goal_R", "p", "R", "v", "w"):
        same(np.array(getattr(s, name)), np.asarray(getattr(op, name)).ravel())
    same([s.goal_swivel, s.swivel, s.swivel_rate], [op.goal_swivel, op.swivel, op.swivel_rate])


def test_operator_filter_matches(same: Callable[[object, object], None], k: Kernels) -> None:
    """Goals that jump (capped steps), turn by up to ~170 deg, and settle; both filters step
    side by side from the same state."""
    s = Session(SessionConfig(scenario="telesar"))
    op = Operator(s.rig.master.binding)
    p = k.operator_params(op)
    st_ = k.operator_state(op)
    rng = np.random.default_rng(15)
    for t in range(3000):
        if t % 250 == 0:
            goal_R = pin.exp3(rng.normal(0, 1.5, 3)) @ op.R if t % 500 else op.R
            goal_p = op.p + rng.normal(0, 0.1 if t % 750 else 0.002, 3)
            op.set_goal(goal_p, goal_R, float(rng.uniform(-2, 2)))
            st_.goal_p[:], st_.goal_R[:], st_.goal_swivel = (
                op.goal_p.tolist(),
                op.goal_R.ravel().tolist(),
                op.goal_swivel,
            )
            st_.scripted = 0
        op.advance()
        k.lib.ts_operator_advance(ctypes.byref(st_), ctypes.byref(p))
        _assert_operator_equal(same, st_, op)
    # Scripted: advance leaves the target alone.
    op.set_target(op.p + 0.01, op.R, np.ones(3), np.zeros(3), 0.3)
    st_ = k.operator_state(op)
    op.advance()
    k.lib.ts_operator_advance(ctypes.byref(st_), ctypes.byref(p))
    _assert_operator_equal(same, st_, op)


def test_operator_wrench_matches_on_the_live_grip(same: Callable[[object, object], None], k: Kernels) -> None:
    s = Session(SessionConfig(scenario="telesar"))
    op = s.operator
    p = k.operator_params(op)
    b = s.rig.master.binding
    d, m, i = b.world.data, b.world.model, b.wrist_site
    R0, p0 = op.R.copy(), op.p.copy()
    vel = np.zeros(6)
    for t in range(600):
        if t == 300:
            op.engaged = False
        if t == 400:
            op.engaged = True
        op.set_target(
            p0 + 0.04 * math.sin(t / 40) * np.ones(3),
            pin.exp3(np.array([0.0, 0.3 * math.sin(t / 60), 0.0])) @ R0,
            np.full(3, 0.1),
            np.array([0.0, 0.2, 0.0]),
            0.0,
        )
        s.step(1)
        st_ = k.operator_state(op)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, i, vel, 0)
        got = np.empty(6)
        k.lib.ts_operator_wrench(
            ctypes.byref(st_),
            ctypes.byref(p),
            ptr(f64(d.site_xpos[i])),
            ptr(f64(d.site_xmat[i])),
            ptr(vel),
            ptr(got),
        )
        same(got, op.apply())
    assert np.abs(op.wrench).max() > 0.1
