"""The compiled engine's packaging and entry points: the import-time checks and their
messages, the engine option of a session, and `step_compiled` over several sessions."""

from __future__ import annotations

import numpy as np
import pytest
from c_calls import count_c_calls

from telesar import engine
from telesar.errors import ParameterError
from telesar.sim.config import SessionConfig, config_from_dict, config_to_dict
from telesar.sim.session import Session

needs_engine = pytest.mark.skipif(not engine.available(), reason=engine.unavailable_reason() or "")


def test_version_mismatch_is_a_clear_error() -> None:
    engine.check_versions(4000001, 4000001)
    with pytest.raises(engine.EngineUnavailableError, match=r"headers 4000001 but MuJoCo library 4000002"):
        engine.check_versions(4000001, 4000002)


def test_missing_extension_says_how_to_build_it(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    from telesar.engine import library

    monkeypatch.setattr(library, "_LIB", None)
    monkeypatch.setattr(library, "_ERROR", None)
    monkeypatch.setattr(library, "LIB_DIR", str(tmp_path))  # a build without the library
    with pytest.raises(engine.EngineUnavailableError, match=r"pip install -e \.") as err:
        engine.load()
    assert "C compiler" in str(err.value) and "engine='python'" in str(err.value)
    assert not engine.available()
    with pytest.raises(ParameterError, match="engine"):
        Session(SessionConfig(scenario="dual_master", engine="compiled"))
    assert SessionConfig().engine == "python"  # the default where it does not load


def test_unknown_engine_is_refused() -> None:
    with pytest.raises(ParameterError, match=r"engine: 'numba' is not an engine"):
        Session(SessionConfig(scenario="dual_master", engine="numba"))


@needs_engine
def test_engine_is_the_default_and_is_recorded() -> None:
    cfg = SessionConfig(scenario="dual_master")
    assert cfg.engine == "compiled"
    d = config_to_dict(cfg)
    assert d["engine"] == "compiled"
    assert config_from_dict({**d, "engine": "python"}).engine == "python"


@needs_engine
def test_step_compiled_equals_stepping_each_session() -> None:
    """One call for several sessions gives each the run it gets alone, bit for bit."""
    configs = [
        SessionConfig(scenario="telesar", seed=1, ft_noise=(0.1, 0.005), accel_noise=0.05),
        SessionConfig(scenario="dual_master", law="symmetric", channel_delay_ticks=3),
        SessionConfig(scenario="dual_master", axes="yaw", law="force_feedback"),
    ]
    alone, together = [Session(c) for c in configs], [Session(c) for c in configs]
    for s in alone + together:
        s.set_operator_goal(s.operator.p + np.array([0.02, 0.01, 0.0]), [1, 0, 0, 0], s.operator.swivel)
    for s in alone:
        s.step(400)
    assert engine.step_compiled(together, 250) == [None, None, None]
    engine.step_compiled(together, 150)
    for a, b in zip(alone, together, strict=True):
        assert b.total_ticks == 400
        wa, wb = a.telemetry.window(400), b.telemetry.window(400)
        for f in wa:
            assert wa[f].tobytes() == wb[f].tobytes(), f


@needs_engine
def test_step_compiled_isolates_errors_and_steps_python_sessions() -> None:
    """A session whose tick raises is reported, the others step on; a Python-engine
    session in the batch is stepped by its own engine."""
    good = Session(SessionConfig(scenario="dual_master"))
    bad = Session(SessionConfig(scenario="dual_master"))
    ref = Session(SessionConfig(scenario="dual_master", engine="python"))
    bad.schedule([{"tick": 5, "kind": "nonsense", "data": {}}])
    errors = engine.step_compiled([good, bad, ref], 20)
    assert errors[0] is None and errors[2] is None
    assert isinstance(errors[1], ParameterError) and "nonsense" in str(errors[1])
    assert good.total_ticks == 20 and ref.total_ticks == 20 and bad.total_ticks == 5


@needs_engine
def test_channel_takes_a_delivery_model() -> None:
    """A per-tick delivered-index model that reproduces a fixed 6-tick delay gives the run
    of channel_delay_ticks=6 bit for bit; one with jitter gives another run."""
    from telesar.engine.compiled import CompiledEngine

    def fixed(first: int, n: int) -> np.ndarray:
        k = np.maximum(np.arange(first, first + n) - 6, 0)
        return np.stack([k, k], axis=1)

    def jitter(first: int, n: int) -> np.ndarray:
        k = np.arange(first, first + n) - 6 - (np.arange(first, first + n) % 5)
        return np.stack([k, k], axis=1)

    runs = []
    for delay, model in ((6, None), (0, fixed), (0, jitter)):
        s = Session(SessionConfig(scenario="dual_master", channel_delay_ticks=delay))
        e: CompiledEngine = s._engine
        if model is not None:
            e.set_delivery(model, max_delay=12)
        s.set_operator_goal(s.operator.p + np.array([0.03, 0.0, 0.02]), [1, 0, 0, 0], 0.0)
        s.step(137)
        s.step(263)
        runs.append(s.telemetry.window(400))
    for f in runs[0]:
        assert runs[0][f].tobytes() == runs[1][f].tobytes(), f
    assert np.max(np.abs(runs[2]["tau_s"] - runs[0]["tau_s"])) > 1e-6


@needs_engine
def test_the_c_batch_runs_without_the_gil() -> None:
    """With thread switching made rare, another Python thread only runs while the stepping
    thread has released the GIL: it advances during a compiled batch."""
    import sys
    import threading

    s = Session(SessionConfig(scenario="dual_master"))
    s.step(10)
    count = [0]
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            count[0] += 1

    old = sys.getswitchinterval()
    sys.setswitchinterval(0.5)
    t = threading.Thread(target=spin, daemon=True)
    try:
        t.start()
        s.step(2)  # hand the GIL over once so that the spinner is running
        before = count[0]
        s.step(3000)  # one C call: the spinner runs meanwhile
        after = count[0]
    finally:
        stop.set()
        sys.setswitchinterval(old)
        t.join()
    assert after > before


@needs_engine
def test_a_batch_over_head_command_boundaries_is_one_c_call(monkeypatch: pytest.MonkeyPatch) -> None:
    """The head's rate command and runaway check run in the C tick: `step(n)` and
    `step_compiled` of n ticks with head boundaries inside make one C call, and the head
    comes out bit for bit as the Python engine's (one tick per call) and the arms as the
    compiled engine's one tick per call."""
    calls = count_c_calls(monkeypatch)

    def run(s: Session, how: str) -> None:
        """The script: a head input off a boundary, a long run, an e-stop, a run; stepped
        one tick per call ("ticks"), by `step(n)` ("step") or with `other` ("batch")."""
        for ticks, action in ((23, None), (437, "look"), (95, "estop")):
            if action == "look":
                s.set_head(yaw=0.7, pitch=-0.3)
            elif action == "estop":
                s.estop("test")
            before = len(calls)
            if how == "ticks":
                for _ in range(ticks):
                    s.step(1)
            elif how == "batch":
                assert engine.step_compiled([s, other], ticks) == [None, None]
                assert calls[before:] == [2]  # both sessions in one C call
            else:
                s.step(ticks)
                assert calls[before:] == [1]

    ref = Session(SessionConfig(engine="python"))
    one = Session(SessionConfig(engine="compiled"))
    alone = Session(SessionConfig(engine="compiled"))
    together, other = Session(SessionConfig(engine="compiled")), Session(SessionConfig(engine="compiled"))
    run(ref, "ticks")
    run(one, "ticks")
    run(alone, "step")
    run(together, "batch")
    assert other.total_ticks == together.total_ticks == ref.total_ticks == 555
    for s in (ref, one, alone, together):
        assert s.status == "estopped" and s.head is not None and s.head.hold is not None

    def head(s: Session) -> bytes:
        h, d = s.head, s.rig.remote.data
        assert h is not None
        parts = (d.qpos[h.qpos_adr], d.qvel[h.dof_adr], d.act[h.act_adr], d.ctrl[h.act_ids], h.target, h.hold)
        return b"".join(np.asarray(p).tobytes() for p in parts)

    for s in (one, alone, together):
        assert head(s) == head(ref)
    for s in (alone, together):
        assert s.rig.remote.data.qpos.tobytes() == one.rig.remote.data.qpos.tobytes()
        wa, wb = one.telemetry.window(555), s.telemetry.window(555)
        for f in wa:
            assert wa[f].tobytes() == wb[f].tobytes(), f
    assert abs(ref.head.q()[0]) > 0.1  # type: ignore[union-attr]  # it did turn
