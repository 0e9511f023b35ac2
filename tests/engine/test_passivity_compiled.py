"""The passivity tools (telesar.control.passivity) in the compiled tick against the Python
reference, under a fixed channel delay where they matter.

For each tool and each law it applies to (wave variables: the position-force law only), on
the 7-DOF telesar rig (the impedance law's modified scheme), the 6-DOF dual master rig and
the one-axis rig: lockstep (both engines from the same state every tick) torques, telemetry,
energy telemetry and the meters within 1e-9 relative, with TDPA actually dissipating; free
running within 1e-6 over 3 s; a live tool switch and law switches mid-run; the C runner's
windows bit for bit `Session.step`'s; state save/restore exact with a tool on.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_crunner import _flat, _runner, _same
from test_crunner import _lockstep as runner_lockstep
from test_differential import (
    DUAL,
    TELESAR,
    YAW,
    Script,
    _at,
    _both,
    _close,
    _goal,
    lockstep,
    s_script_batches,
)

from telesar.engine import batch
from telesar.sim.clock import FakeClock
from telesar.sim.session import ENERGY_FIELDS, Session, SessionConfig

engine = pytest.importorskip("telesar.engine")
if not engine.available():  # pragma: no cover - only without a C compiler at install
    pytest.skip(engine.unavailable_reason() or "", allow_module_level=True)

from telesar.engine.state_io import load_state, save_state  # noqa: E402

#: One-way delay [ticks = ms]: 80 ms round trip, where the delayed coupling generates
#: energy that TDPA has to take out.
DELAY = 40
RIGS = {"telesar": TELESAR, "dual": DUAL, "yaw": YAW}


def _push(scenario: str) -> Script:
    """An operator goal that moves the master fast enough for the delayed coupling to act."""
    return _goal([0.0, 0.06, 0.0]) if scenario == "yaw" else _goal([0.05, -0.04, 0.04])


def _shake(scenario: str) -> Script:
    """The operator's goal moved back and forth every 60 ms (six times): with the stiff
    gains below, the delayed coupling generates energy that TDPA takes out."""
    home: dict[int, np.ndarray] = {}

    def drive(k: int, s: Session) -> None:
        if k % 60 == 0 and k < 360:
            p0 = home.setdefault(id(s), s.operator.p.copy())
            d = np.array([0.0, 0.06, 0.0]) if scenario == "yaw" else np.array([0.05, -0.04, 0.04])
            s.set_operator_goal(p0 + d * (1 - 2 * (k // 60 % 2)), [1.0, 0.0, 0.0, 0.0], s.operator.swivel)

    return drive


#: Stiff position-position gains [N/m, N s/m; rotation x 0.01 m^2] (the paper's defaults
#: barely generate energy at this delay).
STIFF = {
    "impedance": {"K": [300.0] * 3 + [3.0] * 3, "B": [60.0] * 3 + [0.6] * 3},
    "symmetric": {"Kp": [600.0] * 3 + [6.0] * 3, "Kv": [60.0] * 3 + [0.6] * 3},
}


def _config(scenario: str, law: str, tool: str, **kw: Any) -> SessionConfig:
    cfg = replace(RIGS[scenario], law=law, channel_delay_ticks=DELAY, passivity={"tool": tool}, **kw)
    return replace(cfg, params=STIFF.get(law, {})) if "params" not in kw else cfg


def _meters_agree(a: dict[str, Any], b: dict[str, Any], where: str) -> None:
    assert a.keys() == b.keys() and a["tool"] == b["tool"], where
    for k, v in b.items():
        if isinstance(v, float):
            _close(np.array([a[k]]), np.array([v]), f"{where} {k}")


def _memory(s: Session) -> dict[str, np.ndarray]:
    """The tool's state that the next tick uses (NaN: None): the energies received, the
    waves to send, the position-force command pose, the TDPA drift, and the energy and
    wave stamped on the frames sent last (the channel's newest, each way)."""
    p, ch = s.passivity, s.channel
    cmd = p._cmd
    out = {"recv": np.array([p._recv_m, p._recv_s]), "engaged": np.array([float(p._engaged)])}
    sent = (ch._to_slave[-1], ch._to_master[-1])
    out["sent_energy"] = np.array([np.nan if f.energy is None else f.energy for f in sent])
    for name, v in (
        ("wave_m", p._wave_m),
        ("wave_s", p._wave_s),
        ("drift", p._drift),
        ("sent_wave_m", sent[0].wave),
        ("sent_wave_s", sent[1].wave),
    ):
        out[name] = np.full(1, np.nan) if v is None else np.asarray(v, float)
    out["cmd"] = (
        np.full(1, np.nan)
        if cmd is None
        else np.concatenate([cmd.x, np.ravel(cmd.R) if cmd.R is not None else []])
    )
    return out


def _energy_checked(script: Script) -> Script:
    """`script`, and before each tick the energy telemetry row, the meters and the tool's
    memory of the compiled session against the reference's (called for the reference
    first), which must have run the compiled tick."""
    ref: dict[str, Any] = {}

    def drive(k: int, s: Session) -> None:
        if k > 0:
            got = (s.energy_telemetry.window(1), s.passivity_state(), _memory(s))
            if s.config.engine == "python":
                ref["got"] = got
            else:
                assert s._engine.supported() is None, s._engine.supported()
                (row, meters, memory), (rrow, rmeters, rmemory) = got, ref["got"]
                for f in ENERGY_FIELDS:
                    _close(row[f], rrow[f], f"tick {k} energy telemetry {f}")
                _meters_agree(meters, rmeters, f"tick {k}")
                for f, v in rmemory.items():
                    assert memory[f].shape == v.shape, f"tick {k} {f}"
                    _close(memory[f], v, f"tick {k} tool memory {f}")
        script(k, s)

    return drive


#: (rig, law, tool): every tool with every law it applies to; the impedance law's 7-DOF
#: modified scheme on the telesar rig.
CASES = [
    ("telesar", "impedance", "meter"),
    ("telesar", "impedance", "tdpa"),
    ("dual", "impedance", "tdpa"),
    ("yaw", "impedance", "tdpa"),
    ("dual", "symmetric", "meter"),
    ("telesar", "symmetric", "tdpa"),
    ("yaw", "symmetric", "tdpa"),
    ("dual", "force_feedback", "meter"),
    ("telesar", "force_feedback", "tdpa"),
    ("dual", "force_feedback", "tdpa"),
    ("yaw", "force_feedback", "tdpa"),
    ("telesar", "force_feedback", "wave"),
    ("dual", "force_feedback", "wave"),
    ("yaw", "force_feedback", "wave"),
]


@pytest.mark.parametrize(("scenario", "law", "tool"), CASES, ids=["-".join(c) for c in CASES])
def test_lockstep_tool_and_law(scenario: str, law: str, tool: str) -> None:
    ref, com = lockstep(_config(scenario, law, tool), _energy_checked(_shake(scenario)), 360)
    meters = com.passivity_state()
    _meters_agree(meters, ref.passivity_state(), "end")
    assert meters["energy_in_master_J"] != 0.0 and meters["energy_out_slave_J"] != 0.0, meters
    if tool == "tdpa":  # the passivity controllers acted, and kept both observers >= 0
        assert meters["dissipated_J"] > 1e-6, meters
        w = com.energy_telemetry.window()
        assert min(w["W_m"].min(), w["W_s"].min()) >= -1e-12
    else:
        assert meters["dissipated_J"] == 0.0


def test_lockstep_live_tool_and_law_switches() -> None:
    """Tools switched live (the meters restart), a parameter change (the meters go on), a
    law switch (blend, re-alignment ~0.65 s: the tool idles), the wave transform chosen
    while aligning (it engages after), another push, then the meter alone."""
    script = _both(
        _push("dual"),
        _at(60, lambda s: s.set_passivity({"tool": "tdpa"})),
        _at(140, lambda s: s.set_control(params={"B": [30.0] * 3 + [0.3] * 3})),
        _at(200, lambda s: s.set_control("force_feedback")),
        _at(330, lambda s: s.set_passivity({"tool": "wave", "wave_b": 40.0})),
        _at(900, lambda s: s.set_operator_goal(s.operator.p - 0.04, [1, 0, 0, 0], s.operator.swivel)),
        _at(1000, lambda s: s.set_passivity({"tool": "meter"})),
    )
    seen: list[tuple[str, float]] = []

    def watch(k: int, s: Session) -> None:
        if s.config.engine == "compiled" and k == 990:
            seen.append((s.passivity_state()["tool"], s.passivity_state()["energy_in_master_J"]))

    cfg = _config("dual", "impedance", "none", params={})
    _ref, com = lockstep(cfg, _energy_checked(_both(script, watch)), 1100)
    assert seen[0][0] == "wave" and seen[0][1] != 0.0  # the wave tool engaged after the alignment
    assert com.law.name == "force_feedback" and com.passivity_state()["tool"] == "meter"
    assert com.passivity._engaged and com.passivity_state()["energy_in_master_J"] != 0.0


def test_lockstep_estop_stops_the_meters() -> None:
    """An e-stop disengages the tool (its state restarts) in both engines alike."""
    script = _both(_push("telesar"), _at(200, lambda s: s.estop("test")))
    _ref, com = lockstep(_config("telesar", "impedance", "tdpa"), _energy_checked(script), 260)
    assert com.status == "estopped" and com.passivity_state()["energy_in_master_J"] == 0.0


def _free_run(config: SessionConfig, script: Script, ticks: int) -> Session:
    s = Session(replace(config, telemetry_seconds=ticks / 1000))
    s_script_batches(s, script, ticks, batch=60)
    return s


def _agree(a: dict[str, np.ndarray], b: dict[str, np.ndarray], rtol: float) -> None:
    for f in a:
        _close(b[f], a[f], f, rtol=rtol)


FREE = [
    ("telesar", "impedance", "tdpa"),
    ("dual", "symmetric", "tdpa"),
    ("telesar", "force_feedback", "tdpa"),
    ("dual", "force_feedback", "wave"),
    ("yaw", "force_feedback", "wave"),
]


@pytest.mark.parametrize(("scenario", "law", "tool"), FREE, ids=["-".join(c) for c in FREE])
def test_free_running_agreement_3s(scenario: str, law: str, tool: str) -> None:
    """3 s in batches of 60 ticks (the goal shaken, then moved at 1.5 s); the compiled run
    ticks compiled (no Python fallback) and ends with the reference's meters."""
    back = _at(1500, lambda s: s.set_operator_goal(s.operator.p - 0.03, [1, 0, 0, 0], s.operator.swivel))
    script = _both(_shake(scenario), back)
    cfg = _config(scenario, law, tool, ft_noise=(0.1, 0.005))
    a = _free_run(replace(cfg, engine="python"), script, 3000)
    b = _free_run(replace(cfg, engine="compiled"), script, 3000)
    assert b._engine.supported() is None
    _agree(a.telemetry.window(), b.telemetry.window(), 1e-6)
    _agree(a.energy_telemetry.window(), b.energy_telemetry.window(), 1e-6)
    ma, mb = a.passivity_state(), b.passivity_state()
    for k, v in ma.items():
        assert (abs(mb[k] - v) <= 1e-6 * max(1.0, abs(v))) if isinstance(v, float) else mb[k] == v, k
    if tool == "tdpa":
        assert mb["dissipated_J"] > 1e-6


def test_free_running_agreement_3s_with_law_and_tool_switches() -> None:
    """3 s free running: TDPA on the impedance law, a switch to the force-feedback law at
    0.9 s (blend, re-alignment: the tool idles), wave variables at 1.8 s, a push at 2.1 s."""
    script = _both(
        _shake("dual"),
        _at(900, lambda s: s.set_control("force_feedback")),
        _at(1800, lambda s: s.set_passivity({"tool": "wave"})),
        _at(2100, lambda s: s.set_operator_goal(s.operator.p + 0.03, [1, 0, 0, 0], s.operator.swivel)),
    )
    cfg = _config("dual", "impedance", "tdpa")
    a = _free_run(replace(cfg, engine="python"), script, 3000)
    b = _free_run(replace(cfg, engine="compiled"), script, 3000)
    assert b._engine.supported() is None and b.law.name == "force_feedback"
    _agree(a.telemetry.window(), b.telemetry.window(), 1e-6)
    _agree(a.energy_telemetry.window(), b.energy_telemetry.window(), 1e-6)
    ma, mb = a.passivity_state(), b.passivity_state()
    assert mb["tool"] == "wave" and mb["energy_in_master_J"] != 0.0
    for k, v in ma.items():
        assert (abs(mb[k] - v) <= 1e-6 * max(1.0, abs(v))) if isinstance(v, float) else mb[k] == v, k


@pytest.mark.parametrize("tool", ["tdpa", "wave"])
def test_state_save_and_restore_is_exact_with_a_tool_on(tool: str) -> None:
    """Save at tick 250 (the tool engaged, waves in flight), run 300, restore, run again:
    the same 300 ticks bit for bit, energy telemetry and meters included."""
    cfg = replace(_config("telesar", "force_feedback", tool, ft_noise=(0.2, 0.01), seed=2), engine="compiled")
    s = Session(cfg)
    _push("telesar")(0, s)
    s.step(250)
    blob = save_state(s._engine)
    s.step(300)
    first = (s.telemetry.window(300), s.energy_telemetry.window(300), s.passivity_state())
    load_state(s._engine, blob)
    assert s.total_ticks == 250
    s.step(300)
    second = (s.telemetry.window(300), s.energy_telemetry.window(300), s.passivity_state())
    for a, b in zip(first[:2], second[:2], strict=True):
        for f in a:
            assert a[f].tobytes() == b[f].tobytes(), f
    assert first[2] == second[2]
    assert first[2]["energy_in_master_J"] != 0.0


def test_python_batch_continues_a_compiled_one_exactly() -> None:
    """Compiled ticks, then Python ticks (a controller override forces the fallback), then
    compiled again: the all-Python run to 1e-9 (the tool's state crosses over both ways)."""
    cfg = _config("dual", "impedance", "tdpa")
    ref = Session(replace(cfg, engine="python"))
    mix = Session(replace(cfg, engine="compiled"))
    for s in (ref, mix):
        _push("dual")(0, s)
    ref.step(900)
    mix.step(300)
    cm = mix.controllers[0]
    cm.torque = type(cm).torque.__get__(cm)  # an override on the object: Python ticks
    assert mix._engine.supported() is not None
    mix.step(300)
    del cm.torque
    assert mix._engine.supported() is None
    mix.step(300)
    _agree(ref.telemetry.window(), mix.telemetry.window(), 1e-9)
    _agree(ref.energy_telemetry.window(), mix.energy_telemetry.window(), 1e-9)
    _meters_agree(mix.passivity_state(), ref.passivity_state(), "end")


def test_runner_windows_equal_step_with_tool_inputs() -> None:
    """The C runner (fake clock) with a tool switched on, a law switch and the wave tool
    arriving between ticks: bit for bit `Session.step`, the meters and energy rows too."""
    actions = {
        40: lambda s: s.set_operator_goal(s.operator.p + 0.04, [1.0, 0.0, 0.0, 0.0], s.operator.swivel),
        90: lambda s: s.set_passivity({"tool": "tdpa"}),
        260: lambda s: s.set_control("force_feedback"),  # aligning ~1 s: the tool idles
        400: lambda s: s.set_passivity({"tool": "wave"}),
        1300: lambda s: s.set_operator_goal(s.operator.p - 0.04, [1.0, 0.0, 0.0, 0.0], s.operator.swivel),
    }
    cfg = replace(DUAL, engine="compiled", seed=4, channel_delay_ticks=DELAY)
    a, b = runner_lockstep(cfg, actions, 1500)
    _same(a, b)
    assert a.passivity_state() == b.passivity_state()
    ea, eb = a.energy_telemetry.window(), b.energy_telemetry.window()
    for f in ea:
        assert ea[f].tobytes() == eb[f].tobytes(), f
    assert a.passivity_state()["tool"] == "wave" and a.passivity_state()["energy_in_master_J"] != 0.0


def test_a_snapshot_read_inside_a_window_has_the_copys_meters(monkeypatch: pytest.MonkeyPatch) -> None:
    """A snapshot read while a window is open (C's state copied, the window left open)
    shows the meters and the channel's counters of that tick, bit for bit those of the
    session `step` leaves there."""
    cfg = replace(_config("telesar", "impedance", "tdpa"), engine="compiled", seed=2)
    r = _runner(FakeClock())
    s, ref = Session(cfg), Session(cfg)
    h = r.add(s)
    for session in (s, ref):
        _shake("telesar")(0, session)
    closed: list[int] = []
    for target in (23, 57, 131, 260, 377):
        while h.live_tick() < target:
            r.cycle()
        assert h._window
        h.invalidate()
        monkeypatch.setattr(batch, "close_window", lambda *a: closed.append(1))
        snap = h.snapshot(max_age=0, wait=0)
        monkeypatch.undo()
        assert not closed and h._window
        ref.step(snap.tick - ref.tick)
        want = ref.snapshot()
        assert _flat(snap.passivity) == _flat(want.passivity), snap.tick
        assert _flat(snap.network) == _flat(want.network), snap.tick
        assert snap.network["to_slave"]["delay_ms"] == float(min(snap.tick - 1, DELAY))  # the line filling
    assert snap.passivity["energy_in_master_J"] != 0.0
    r.remove(h)


def test_replay_of_a_compiled_recording_with_tools_is_exact(tmp_path: Path) -> None:
    """A compiled recording with the tool switched live (TDPA, then wave variables after a
    law switch) replays bit for bit."""
    from telesar.recording.queued import start_recording
    from telesar.recording.replay import replay

    s = Session(
        replace(_config("dual", "impedance", "none"), engine="compiled", seed=3, ft_noise=(0.1, 0.005))
    )
    s.step(50)
    rec = start_recording(s, str(tmp_path / "run.mcap"))
    _shake("dual")(0, s)
    s.set_passivity({"tool": "tdpa"})
    s.step(300)
    s.set_control("force_feedback")
    s.set_passivity({"tool": "wave"})
    s.step(300)
    s.stop_recording()
    report = replay(rec.path)
    assert report.states >= 50
    assert report.max_deviation == 0.0, report.deviation
