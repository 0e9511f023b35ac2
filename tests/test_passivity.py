"""Passivity tools on the one-axis contact task of E7 (telesar.experiments.stability):
wave variables keep the channel passive under constant delay; without them the same
position-force run generates energy; TDPA keeps each port's observed energy >= 0 under
100-400 ms and jitter, and bounds the symmetric law at gains that oscillate without it."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from typing import Any

import pytest

from telesar.control.passivity import validate
from telesar.errors import ParameterError
from telesar.experiments.stability import HIGH_GAIN, RunSpec, contact_run

#: Energy [J] a passive channel may show generated: float rounding over 3500 ticks.
EPS = 1e-9


def _runs(specs: list[RunSpec]) -> list[dict[str, Any]]:
    with ProcessPoolExecutor(2) as ex:
        return list(ex.map(contact_run, specs))


#: Position-force servo gains of the wave test: Kp = 300 N/m, Kv = 20 N s/m (K_f = 2).
PF_GAINS = {"Kp": [300.0, 19.6, 19.6, 0.196, 0.196, 0.196], "Kv": [20.0, 19.6, 19.6, 0.196, 0.196, 0.196]}


@pytest.mark.slow
def test_wave_variables_keep_the_channel_passive_under_constant_delay() -> None:
    """Force-feedback law at PF_GAINS against the stiff wall, wave impedance b = 20 N s/m,
    round trips 10 ms .. 1 s: the wave channel never gives out more energy than it got (the
    ports' sum telescopes to the energy in transit). The same run without the transform at
    200 ms generates energy (> 0.02 J)."""
    delays = (10.0, 200.0, 1000.0)
    specs = [RunSpec("force_feedback", "wave", d, "stiff", params=PF_GAINS) for d in delays]
    specs.append(RunSpec("force_feedback", "none", 200.0, "stiff", params=PF_GAINS))
    *waves, plain = _runs(specs)
    for r in waves:
        assert r["energy_generated_J"] <= EPS, r
    assert plain["energy_generated_J"] > 0.02, plain


@pytest.mark.slow
def test_tdpa_observers_stay_non_negative_under_delay_and_jitter() -> None:
    """Passivity observers W = energy received from the other port - energy put out here
    stay >= -EPS at both ports, for 100-400 ms round trips with 5-20 ms jitter."""
    specs = [
        RunSpec("symmetric", "tdpa", 100.0, "stiff", params=HIGH_GAIN, network={"jitter_ms": 5.0}),
        RunSpec("impedance", "tdpa", 400.0, "paper", network={"jitter_ms": 20.0, "loss": 0.05}),
        RunSpec("force_feedback", "tdpa", 200.0, "stiff", network={"jitter_ms": 10.0}),
    ]
    for r in _runs(specs):
        assert r["observer_min_J"] >= -EPS, r
        assert r["energy_generated_J"] <= EPS, r


@pytest.mark.slow
def test_symmetric_high_gain_oscillates_without_tdpa_and_not_with_it() -> None:
    """Kp = 3000 N/m, Kv = 2 N s/m, stiff wall, 100 ms round trip: without TDPA the contact
    oscillates (the network generates joules, the arms reverse >= 6 times); with TDPA the
    same run is bounded and settles. The paper's gains are stable without TDPA."""
    off, on, paper = _runs(
        [
            RunSpec("symmetric", "none", 100.0, "stiff", params=HIGH_GAIN),
            RunSpec("symmetric", "tdpa", 100.0, "stiff", params=HIGH_GAIN),
            RunSpec("symmetric", "none", 100.0, "stiff"),
        ]
    )
    assert not off["stable"] and off["energy_generated_J"] > 1.0 and off["reversals"] >= 6, off
    assert on["stable"] and on["energy_generated_J"] <= EPS, on
    assert on["peak_force_N"] < 0.5 * off["peak_force_N"]
    assert paper["stable"], paper


def test_tool_validation_names_the_field() -> None:
    with pytest.raises(ParameterError, match="tool"):
        validate("symmetric", {"tool": "wave"})
    with pytest.raises(ParameterError, match="wave_b"):
        validate("force_feedback", {"tool": "wave", "wave_b": 0})
    with pytest.raises(ParameterError, match="tool"):
        validate("impedance", {"tool": "magic"})
    assert validate("force_feedback", {"tool": "wave", "wave_b": 50}).wave_b == 50.0


@pytest.mark.parametrize(
    ("law", "tool"), [("force_feedback", "wave"), ("force_feedback", "tdpa"), ("impedance", "tdpa")]
)
def test_tools_on_the_six_axis_task(law: str, tool: str) -> None:
    """The 6-D wrist task (E2's rig, poses with rotations): the hand pushes the virtual slave
    into the wall through a 100 ms round trip (constant for the waves; with 3 ms jitter for
    TDPA: wave variables are passive only for a constant delay, a jittery one makes them
    generate energy); the wave channel and the TDPA ports stay passive (rotation parts
    included: wave impedance b x 0.01 m^2 on rotations)."""
    from telesar.sim.session import Environment, Session, SessionConfig

    s = Session(
        SessionConfig(
            scenario="dual_master",
            law=law,
            environment=Environment(wall=True, wall_x=0.30),
            network={"delay_ms": 50, "jitter_ms": 0.0 if tool == "wave" else 3.0},
            passivity={"tool": tool},
        )
    )
    home = s.snapshot().target_position
    s.set_operator_goal(home + [0.12, 0.02, 0.0], [0.9962, 0.0, 0.0, 0.0872], 0.0)
    worst = 0.0
    for _ in range(15):
        s.step(100)
        st = s.passivity_state()
        worst = min(worst, st["observer_master_J"], st["observer_slave_J"])
        assert st["energy_generated_J"] <= EPS, st
    assert s.status == "running", s.fault
    assert worst >= -EPS
    assert s.passivity_state()["energy_in_master_J"] != 0.0  # the meters saw the motion


def test_wave_variables_under_jitter_are_not_passive() -> None:
    """Why TDPA exists: with a time-varying delay (3 ms jitter) the held and skipped wave
    samples make the wave channel generate energy on the same 6-D push."""
    from telesar.sim.session import Environment, Session, SessionConfig

    s = Session(
        SessionConfig(
            scenario="dual_master",
            law="force_feedback",
            environment=Environment(wall=True, wall_x=0.30),
            network={"delay_ms": 50, "jitter_ms": 3.0},
            passivity={"tool": "wave"},
        )
    )
    home = s.snapshot().target_position
    s.set_operator_goal(home + [0.12, 0.02, 0.0], [0.9962, 0.0, 0.0, 0.0872], 0.0)
    s.step(1500)
    assert s.passivity_state()["energy_generated_J"] > 1e-3
