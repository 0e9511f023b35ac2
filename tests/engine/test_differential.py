"""The compiled engine against the Python reference tick.

Lockstep: each tick the Python session's whole state (worlds, filters, operator, channel,
safety layers, aligner, rng) is copied into the compiled session, both run that tick, and
their torques and telemetry rows must agree to 1e-9 relative. Free running: the two engines
from the same start agree to 1e-6 over 3 s. Within the compiled engine: bit-for-bit
determinism, exact state save/restore, and `replay` of a compiled recording.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from telesar.sim.session import Environment, Session, SessionConfig

engine = pytest.importorskip("telesar.engine")
if not engine.available():  # pragma: no cover - only without a C compiler at install
    pytest.skip(engine.unavailable_reason() or "", allow_module_level=True)

from telesar.engine.state_io import load_state, save_state  # noqa: E402
from telesar.sim.session import compiled_engine  # noqa: E402

RTOL = 1e-9
Script = Callable[[int, Session], None]


def _goal(offset: list[float], wxyz: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)) -> Script:
    """At tick 0, an operator goal `offset` [m] from the home target."""

    def drive(k: int, s: Session) -> None:
        if k == 0:
            s.set_operator_goal(s.operator.p + np.array(offset), list(wxyz), s.operator.swivel)

    return drive


def _both(*scripts: Script) -> Script:
    def drive(k: int, s: Session) -> None:
        for f in scripts:
            f(k, s)

    return drive


def _at(tick: int, action: Callable[[Session], None]) -> Script:
    def drive(k: int, s: Session) -> None:
        if k == tick:
            action(s)

    return drive


def _close(a: np.ndarray, b: np.ndarray, what: str, rtol: float = RTOL) -> None:
    """`a` equals the reference `b` within `rtol` of max(1, |b|), NaN where `b` is NaN."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    nan = np.isnan(b)
    assert np.array_equal(np.isnan(a), nan), f"{what}: NaN pattern differs"
    scale = max(1.0, float(np.max(np.abs(b[~nan]), initial=0.0)))
    err = float(np.max(np.abs(a[~nan] - b[~nan]), initial=0.0))
    assert err <= rtol * scale, f"{what}: {err:.3g} > {rtol:g} x {scale:.3g}"


def lockstep(config: SessionConfig, script: Script, ticks: int) -> tuple[Session, Session]:
    ref = Session(replace(config, engine="python"))
    com = Session(replace(config, engine="compiled"))
    mirror = compiled_engine(ref)  # reads the reference session's objects into a C state
    fields = list(ref.telemetry.fields)
    for k in range(ticks):
        script(k, ref)
        script(k, com)
        load_state(com._engine, save_state(mirror))
        ref.step(1)
        com.step(1)
        where = f"tick {k} ({ref.status}, {ref.fault})"
        assert com.status == ref.status and com.fault == ref.fault, where
        _close(com.tau_m, ref.tau_m, f"{where} tau_m")
        _close(com.tau_s, ref.tau_s, f"{where} tau_s")
        rc, rr = com.telemetry.window(1), ref.telemetry.window(1)
        for f in fields:
            _close(rc[f], rr[f], f"{where} telemetry {f}")
        _same_head(com, ref, where)
    return ref, com


def _head_bits(s: Session) -> dict[str, np.ndarray]:
    """The head's controller state and its servo's MjData entries (rate command, set-point,
    joint state)."""
    h = s.head
    assert h is not None
    d = s.rig.remote.data
    return {
        "ctrl": d.ctrl[h.act_ids].copy(),
        "act": d.act[h.act_adr].copy(),
        "q": d.qpos[h.qpos_adr].copy(),
        "qd": d.qvel[h.dof_adr].copy(),
        "target": h.target.copy(),
        "velocity": h.velocity.copy(),
        "hold": np.full(2, np.nan) if h.hold is None else h.hold.copy(),
    }


def _same_head(a: Session, b: Session, where: str) -> None:
    """Both engines' heads bit for bit: the rate command is the same floating-point
    operations on the same state, and the head's joints are a tree of their own."""
    if a.head is None:
        return
    ha, hb = _head_bits(a), _head_bits(b)
    for k in ha:
        assert ha[k].tobytes() == hb[k].tobytes(), f"{where} head {k}: {ha[k]} != {hb[k]}"


TELESAR = SessionConfig(scenario="telesar")
DUAL = SessionConfig(scenario="dual_master")
YAW = SessionConfig(scenario="dual_master", axes="yaw")


def _swivel_goal(offset: list[float], swivel: float) -> Script:
    """At tick 0 an operator goal `offset` [m] from home, the elbow swivel moved by `swivel`."""

    def drive(k: int, s: Session) -> None:
        if k == 0:
            s.set_operator_goal(
                s.operator.p + np.array(offset), [1.0, 0.0, 0.0, 0.0], s.operator.swivel + swivel
            )

    return drive


@pytest.mark.parametrize("law", ["impedance", "symmetric", "force_feedback"])
def test_lockstep_telesar_laws(law: str) -> None:
    """The 6-DOF master and 7-DOF slave: modified scheme, swivel IK, shoulder-roll PD."""
    lockstep(replace(TELESAR, law=law), _swivel_goal([0.03, -0.02, 0.02], 0.15), 400)


def test_lockstep_slowed_goals_run_compiled() -> None:
    """A goal with a speed cap below the default (`max_speed`), then one that takes a given
    time (`ramp_time`): the target's step is capped the same in C, and the compiled session
    runs them compiled (it used to hand them to the Python tick)."""
    seen: list[str | None] = []

    def drive(k: int, s: Session) -> None:
        p0 = s.operator.p
        if k == 0:
            s.set_operator_goal(
                p0 + np.array([0.04, -0.03, 0.02]), [1.0, 0.0, 0.0, 0.0], s.operator.swivel, max_speed=0.05
            )
        if k == 150:
            s.set_operator_goal(
                p0 + np.array([-0.05, 0.02, -0.03]), [1.0, 0.0, 0.0, 0.0], s.operator.swivel, ramp_time=0.4
            )
        if s.config.engine == "compiled" and k in (1, 151):
            seen.append(s._engine.supported())  # type: ignore[union-attr]

    ref, com = lockstep(replace(TELESAR, law="impedance"), drive, 300)
    assert seen == [None, None]
    assert ref.operator.max_speed < 1.0  # the ramp's cap, not the default
    for sess in (ref, com):  # the target moves at most at the ramp's cap
        assert float(np.linalg.norm(sess.operator.v)) <= ref.operator.max_speed * (1 + 1e-12)


def test_lockstep_telesar_noise_delay_weight() -> None:
    cfg = replace(
        TELESAR,
        ft_noise=(0.2, 0.01),
        accel_noise=0.05,
        accel_bias=0.02,
        channel_delay_ticks=5,
        environment=Environment(forearm_weight=True, partner=True),
        seed=11,
    )
    lockstep(cfg, _swivel_goal([0.02, 0.02, -0.03], -0.1), 300)


def test_lockstep_telesar_switch_align_estop() -> None:
    """A law switch after the arms moved apart re-aligns the slave (aligning), then e-stop."""
    moved = _swivel_goal([0.05, 0.0, 0.04], 0.1)
    switch = _at(150, lambda s: s.set_control("force_feedback"))
    stop = _at(380, lambda s: s.estop("test"))
    _ref, com = lockstep(TELESAR, _both(moved, switch, stop), 450)
    assert com.status == "estopped"


@pytest.mark.parametrize("law", ["impedance", "symmetric", "force_feedback"])
def test_lockstep_dual_master_laws(law: str) -> None:
    lockstep(replace(DUAL, law=law), _goal([0.03, -0.04, 0.02]), 400)


@pytest.mark.parametrize("law", ["impedance", "symmetric", "force_feedback"])
def test_lockstep_one_axis(law: str) -> None:
    """Experiment 1's configuration: all but the shoulder yaw locked, the arc task."""
    lockstep(replace(YAW, law=law), _goal([0.0, 0.05, 0.0]), 300)


def test_lockstep_noise_delay_payload() -> None:
    cfg = replace(
        DUAL,
        ft_noise=(0.2, 0.01),
        channel_delay_ticks=7,
        environment=Environment(forearm_weight=True),
        seed=5,
    )
    lockstep(cfg, _goal([0.02, 0.03, -0.02]), 300)


def test_lockstep_law_switch_blend_and_alignment() -> None:
    """A law switch blends the torques over 100 ms and re-aligns the slave."""
    switch = _at(120, lambda s: s.set_control("symmetric", {"Kp": [60.0] * 3 + [0.5] * 3}))
    params = _at(320, lambda s: s.set_control(params={"Kv": [30.0] * 3 + [0.3] * 3}))
    _ref, com = lockstep(replace(DUAL, law="impedance"), _both(_goal([0.04, 0.0, 0.03]), switch, params), 480)
    assert com.law.name == "symmetric"


def test_lockstep_estop_and_fault() -> None:
    def blow_up(s: Session) -> None:
        s.rig.worlds[0].data.qvel[0] = 40.0  # faster than UNSTABLE_SPEED: a fault

    lockstep(DUAL, _both(_goal([0.02, 0.0, 0.0]), _at(60, blow_up)), 140)
    lockstep(DUAL, _both(_goal([0.02, 0.0, 0.0]), _at(50, lambda s: s.estop("test"))), 120)


def test_lockstep_non_finite_state_is_restored() -> None:
    def poison(s: Session) -> None:
        s.rig.worlds[0].data.qpos[1] = np.nan

    _ref, com = lockstep(DUAL, _at(30, poison), 60)
    assert com.status == "faulted" and "non-finite" in (com.fault or "")


def s_script_batches(s: Session, script: Script, ticks: int, batch: int = 50) -> None:
    """Run `ticks` ticks in batches, the script called at each batch start."""
    for k in range(0, ticks, batch):
        script(k, s)
        s.step(min(batch, ticks - k))


def _run(config: SessionConfig, script: Script, ticks: int) -> dict[str, np.ndarray]:
    s = Session(replace(config, telemetry_seconds=ticks / 1000))
    s_script_batches(s, script, ticks)
    return s.telemetry.window()


@pytest.mark.parametrize(
    "config",
    [
        TELESAR,
        replace(TELESAR, law="symmetric", ft_noise=(0.1, 0.005), accel_noise=0.05),
        DUAL,
        YAW,
        replace(DUAL, law="force_feedback", ft_noise=(0.1, 0.005)),
    ],
    ids=["telesar", "telesar-noise", "dual", "yaw", "dual-ff-noise"],
)
def test_free_running_agreement_3s(config: SessionConfig) -> None:
    script = _both(_goal([0.04, -0.03, 0.02]), _at(1500, lambda s: s.set_control("symmetric")))
    a = _run(replace(config, engine="python"), script, 3000)
    b = _run(replace(config, engine="compiled"), script, 3000)
    for f in a:
        _close(b[f], a[f], f, rtol=1e-6)


@pytest.mark.parametrize("config", [TELESAR, DUAL], ids=["telesar", "dual"])
def test_compiled_is_deterministic(config: SessionConfig) -> None:
    cfg = replace(
        config, engine="compiled", ft_noise=(0.2, 0.01), accel_noise=0.05, seed=9, channel_delay_ticks=3
    )
    script = _goal([0.03, 0.02, -0.01])
    a, b = _run(cfg, script, 1500), _run(cfg, script, 1500)
    for f in a:
        assert a[f].tobytes() == b[f].tobytes(), f


@pytest.mark.parametrize("config", [TELESAR, DUAL], ids=["telesar", "dual"])
def test_state_save_and_restore_is_exact(config: SessionConfig) -> None:
    """Save at tick k, run m ticks, restore, run again: the same m ticks bit for bit."""
    cfg = replace(
        config, engine="compiled", ft_noise=(0.2, 0.01), accel_noise=0.05, seed=2, channel_delay_ticks=4
    )
    s = Session(cfg)
    s.set_operator_goal(s.operator.p + [0.03, 0.0, 0.02], [1, 0, 0, 0], 0.0)
    s.step(250)
    blob = save_state(s._engine)
    s.step(300)
    first = s.telemetry.window(300)
    q_first = s.rig.worlds[0].data.qpos.copy()
    load_state(s._engine, blob)
    assert s.total_ticks == 250
    s.step(300)
    second = s.telemetry.window(300)
    for f in first:
        assert first[f].tobytes() == second[f].tobytes(), f
    assert q_first.tobytes() == s.rig.worlds[0].data.qpos.tobytes()


@pytest.mark.parametrize("config", [TELESAR, DUAL], ids=["telesar", "dual"])
def test_replay_of_a_compiled_recording_is_exact(tmp_path: Path, config: SessionConfig) -> None:
    from telesar.recording.queued import start_recording
    from telesar.recording.replay import replay

    s = Session(replace(config, engine="compiled", seed=3, ft_noise=(0.1, 0.005), accel_noise=0.05))
    s.step(100)
    rec = start_recording(s, str(tmp_path / "run.mcap"))
    s.set_operator_goal(s.operator.p + [0.03, 0.0, 0.0], [1, 0, 0, 0], 0.0)
    s.step(300)
    s.set_control("symmetric")
    s.step(300)
    s.estop("test")
    s.step(50)
    s.stop_recording()
    from telesar.recording import reader

    assert reader.read(rec.path).config["session"]["engine"] == "compiled"
    report = replay(rec.path)
    assert report.states >= 60
    assert report.max_deviation == 0.0, report.deviation


@pytest.mark.parametrize("config", [TELESAR, DUAL], ids=["telesar", "dual"])
def test_reset_gives_the_fresh_run_again(config: SessionConfig) -> None:
    """After a reset (with a fault, a law switch and noise before it) the compiled engine
    re-runs what a fresh session runs, bit for bit."""
    cfg = replace(config, engine="compiled", ft_noise=(0.1, 0.005), accel_noise=0.05, channel_delay_ticks=2)
    script = _goal([0.02, 0.01, 0.02])
    fresh = _run(cfg, script, 400)
    s = Session(replace(cfg, telemetry_seconds=0.4))
    s_script_batches(s, _both(script, _at(100, lambda x: x.set_control("symmetric"))), 300)
    s.rig.worlds[0].data.qvel[0] = 40.0  # a fault
    s.step(5)
    assert s.status == "faulted"
    s.reset()
    s.set_control("impedance")  # the fresh run's law (reset keeps the law)
    s.reset()
    s_script_batches(s, script, 400)
    again = s.telemetry.window()
    for f in fresh:
        assert fresh[f].tobytes() == again[f].tobytes(), f


def test_lockstep_energy_watchdog_trips_alike() -> None:
    """The kinetic energy watchdog trips both engines at the same tick with the same
    reason (the saturation watchdog's kernel is checked against SafetyLayer in
    test_ckernels.py)."""

    def fling(s: Session) -> None:
        s.rig.worlds[1].data.qvel[:2] = 15.0  # below the runaway speed, far above 30 J

    _ref, com = lockstep(TELESAR, _at(20, fling), 60)
    assert "kinetic energy" in (com.fault or "")


def test_python_channel_mirrors_the_compiled_line() -> None:
    """Between batches of any length the Python channel holds the frames the Python engine's
    Channel would hold (its readers see the same line)."""
    cfg = replace(TELESAR, channel_delay_ticks=40)
    ref, com = Session(replace(cfg, engine="python")), Session(replace(cfg, engine="compiled"))
    for s in (ref, com):
        s.set_operator_goal(s.operator.p + np.array([0.03, 0.0, 0.02]), [1, 0, 0, 0], s.operator.swivel)
    for n in (7, 13, 50, 1, 1, 39, 41, 3):
        ref.step(n)
        com.step(n)
        for a, b in (
            (ref.channel._to_slave, com.channel._to_slave),
            (ref.channel._to_master, com.channel._to_master),
        ):
            assert len(a) == len(b)
            xa = np.array([f.pose.x for f in a])
            xb = np.array([f.pose.x for f in b])
            assert np.allclose(xa, xb, rtol=0, atol=1e-9)


# -- the slave head (issue 9): its rate command and runaway check in the C tick ---------------
def _look(tick: int, yaw: float, pitch: float) -> Script:
    return _at(tick, lambda s: s.set_head(yaw=yaw, pitch=pitch))


def _holding(s: Session) -> bool:
    return s.head is not None and s.head.hold is not None


def test_lockstep_head_inputs_and_estop_while_it_moves() -> None:
    """Head inputs off and on a command boundary (tick 90: applied before that tick's
    command in both engines), the arms moving too, then an e-stop with the head at speed:
    it brakes at once in both."""
    script = _both(
        _swivel_goal([0.02, 0.0, 0.02], 0.1),
        _look(23, 0.9, -0.3),
        _look(90, -0.4, 0.5),
        _at(203, lambda s: s.estop("test")),
    )
    ref, com = lockstep(TELESAR, script, 300)
    assert com.status == "estopped" and _holding(com) and _holding(ref)
    assert ref.head is not None and np.max(np.abs(ref.head.q())) > 0.1  # it did turn


def test_lockstep_head_brakes_at_the_next_boundary_after_a_fault() -> None:
    """An arm fault while the head turns: both engines brake the head at the next command
    boundary (tick 70), not before."""
    seen: list[tuple[int, bool, bool]] = []

    def blow_up(s: Session) -> None:
        s.rig.worlds[1].data.qvel[0] = 40.0  # the slave faster than UNSTABLE_SPEED

    def watch(k: int, s: Session) -> None:
        if s.config.engine == "compiled":
            seen.append((s.total_ticks, s.fault is not None, _holding(s)))

    _ref, com = lockstep(TELESAR, _both(_look(10, 1.0, 0.4), _at(63, blow_up), watch), 90)
    assert com.status == "faulted" and "joint speed" in (com.fault or "")
    faulted = [t for t, f, _ in seen if f]
    held = [t for t, _, h in seen if h]
    assert faulted[0] == 64 and held[0] == 71  # the command of tick 70 braked; seen after it


def test_lockstep_head_runaway_trips_alike() -> None:
    """A runaway head faults both engines at the same tick with the same reason."""

    def fling(s: Session) -> None:
        h = s.head
        assert h is not None
        s.rig.remote.data.qvel[h.dof_adr[1]] = 15.0  # > RUNAWAY_SPEED = 10 rad/s

    _ref, com = lockstep(TELESAR, _both(_look(5, 0.5, 0.2), _at(37, fling)), 60)  # same tick: lockstep
    assert re.fullmatch(r"head head_tilt_joint: joint speed 1\d\.\d rad/s > 10 rad/s", com.fault or "")
