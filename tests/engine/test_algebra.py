"""The compiled engine's arm algebra (MuJoCo's C API on the controllers' nominal model)
against Pinocchio (arms/model.py, the reference) on random in-range states: wrist pose,
Jacobian, Jdot*qdot, Newton-Euler, gravity and mass matrix to 1e-12 relative; full,
reduced (locked-joint) and payload models."""

from __future__ import annotations

import numpy as np
import pytest

from telesar.arms.model import ArmModel
from telesar.arms.spec import LEFT_MASTER, MASTER, RIGHT_MASTER, SLAVE

engine = pytest.importorskip("telesar.engine")
if not engine.available():  # pragma: no cover - only without a C compiler at install
    pytest.skip(engine.unavailable_reason() or "", allow_module_level=True)

from telesar.engine.nominal import ArmAlgebra  # noqa: E402

RTOL = 1e-12


def _close(got: np.ndarray, ref: np.ndarray, what: str) -> None:
    """Equal to RTOL relative to the quantity's magnitude (entries near zero included)."""
    scale = max(1.0, float(np.max(np.abs(ref))))
    err = float(np.max(np.abs(np.asarray(got) - np.asarray(ref))))
    assert err <= RTOL * scale, f"{what}: max error {err:.3g} > {RTOL:g} x {scale:.3g}"


def _states(arm: ArmModel, rng: np.random.Generator, count: int):
    lo = np.maximum(arm.q_min, -np.pi)
    hi = np.minimum(arm.q_max, np.pi)
    for _ in range(count):
        yield rng.uniform(lo, hi), rng.normal(0.0, 1.5, arm.nv), rng.normal(0.0, 5.0, arm.nv)


def _check(arm: ArmModel, alg: ArmAlgebra, seed: int, count: int = 25) -> None:
    rng = np.random.default_rng(seed)
    for q, qd, qdd in _states(arm, rng, count):
        c = alg.evaluate(q, qd, qdd)
        p, R, _, J, jdq = arm.wrist_arrays(q, qd)
        _close(c["p"], p, "wrist position")
        _close(c["R"], R, "wrist rotation")
        _close(c["J"], J, "Jacobian")
        _close(c["jdot_qdot"], jdq, "Jdot qdot")
        _close(c["tau"], arm.rnea(q, qd, qdd), "Newton-Euler")
        _close(c["g"], arm.gravity(q), "gravity")
        _close(c["M"], arm.mass_matrix(q), "mass matrix")


@pytest.mark.parametrize(
    "spec", [SLAVE, MASTER, RIGHT_MASTER, LEFT_MASTER], ids=lambda s: f"{s.name}-{s.file}"
)
def test_full_models_match_pinocchio(spec) -> None:
    arm = ArmModel(spec)
    _check(arm, ArmAlgebra(arm), seed=1)


def test_reduced_one_axis_models_match_pinocchio() -> None:
    """Experiment 1: every joint but the shoulder yaw welded at a pose (both masters)."""
    rng = np.random.default_rng(7)
    for spec in (RIGHT_MASTER, LEFT_MASTER):
        names = ArmModel.all_joint_names(spec)
        locked = {n: float(rng.uniform(0.1, 0.6)) for n in names if n != "JT1_joint"}
        locked = {n: -v if n == "JT3_joint" else v for n, v in locked.items()}  # JT3 range is <= 0
        arm = ArmModel(spec, locked)
        assert arm.nv == 1
        _check(arm, ArmAlgebra(arm), seed=2)


def test_reduced_dual_master_axes_match_pinocchio() -> None:
    """A reduced model with several free joints (the wrist welded, the arm axes free)."""
    names = ArmModel.all_joint_names(RIGHT_MASTER)
    locked = {n: 0.2 for n in names[3:]}
    arm = ArmModel(RIGHT_MASTER, locked)
    assert arm.nv == 3
    _check(arm, ArmAlgebra(arm), seed=3)


@pytest.mark.parametrize("spec", [SLAVE, LEFT_MASTER], ids=lambda s: s.file)
def test_payload_models_match_pinocchio(spec) -> None:
    """The 0.5 kg forearm weight of experiment 3, in both engines' dynamic models; the
    nominal gravity (classical laws) stays the CAD model's."""
    arm = ArmModel(spec)
    arm.set_payload("forearm_weight", 0.5)
    alg = ArmAlgebra(arm, payload_mass=0.5)
    _check(arm, alg, seed=4)
    q = np.full(arm.nv, 0.3)
    g_nominal = alg.evaluate(q, np.zeros(arm.nv), np.zeros(arm.nv), payload=False)["g"]
    _close(g_nominal, arm.nominal_gravity(q), "nominal gravity")
    assert np.max(np.abs(g_nominal - arm.gravity(q))) > 0.1  # the weight is felt


def test_nominal_model_is_not_the_plant() -> None:
    """The controllers' model is their own MjData: evaluating it leaves a plant untouched."""
    import mujoco

    arm = ArmModel(SLAVE)
    alg = ArmAlgebra(arm)
    plant = mujoco.MjModel.from_xml_path(SLAVE.path)
    data = mujoco.MjData(plant)
    before = data.qpos.copy()
    alg.evaluate(np.full(7, 0.4), np.zeros(7), np.zeros(7))
    assert alg.nominal.data is not data
    np.testing.assert_array_equal(data.qpos, before)
