"""Experiments E1-E6: the metric contract, the paper's orderings, the CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from functools import cache
from typing import Any

import pytest

from telesar import cli
from telesar.experiments import registry

LAWS3 = ("symmetric", "force_feedback", "impedance")


@cache
def result(name: str) -> dict[str, Any]:
    return registry.run(name)


def _finite(d: dict[str, Any]) -> None:
    for v in d.values():
        if isinstance(v, dict):
            _finite(v)
        elif isinstance(v, float):
            assert math.isfinite(v)


def test_names() -> None:
    assert registry.names() == ["E1", "E2", "E3", "E4", "E5", "E6", "E7"]


def test_e1_table6_orderings() -> None:
    """Table 6: following best with impedance, operational force worst with symmetric,
    force presentation worst with force feedback."""
    r = result("E1")
    m = r["metrics"]
    assert set(m) == set(LAWS3)
    for law in LAWS3:
        assert set(m[law]) >= {"following_rms_error", "operational_force_peak_N", "force_presentation_error"}
    _finite(m)
    assert m["impedance"]["following_rms_error"] < min(
        m[k]["following_rms_error"] for k in ("symmetric", "force_feedback")
    )
    assert m["symmetric"]["operational_force_peak_N"] > max(
        m[k]["operational_force_peak_N"] for k in ("impedance", "force_feedback")
    )
    assert m["force_feedback"]["force_presentation_error"] > 3 * max(
        m[k]["force_presentation_error"] for k in ("impedance", "symmetric")
    )
    # eq 5 in the contact phase: F_o = F_e within 5% for the impedance law.
    assert m["impedance"]["force_presentation_error"] < 0.05
    assert r["ranking"] == r["paper"]["ranking"]


def test_e6_head_follows_and_stereo_is_within_1px() -> None:
    """E6: the head tracks the scripted look within a few degrees, lags by about the input
    period plus the controller's response, and the stereo pair has disparity f b / Z."""
    r = result("E6")
    m = r["metrics"]
    assert set(m) >= {"head_tracking_rms_deg", "head_lag_ms", "stereo_max_error_px"}
    assert r["units"]["head_lag_ms"] == "ms"
    assert 0.0 < m["head_tracking_rms_deg"] < 3.0
    assert 5.0 <= m["head_lag_ms"] <= 60.0
    assert m["stereo_max_error_px"] <= 1.0
    assert set(m["stereo_disparity_px"]) == {"b54mm_z0.5m", "b54mm_z1m", "b74mm_z0.5m", "b74mm_z1m"}
    for case, d in m["stereo_disparity_px"].items():
        assert abs(d - m["stereo_expected_px"][case]) <= 1.0
    assert set(r["series"]["head"]["signals"]) == {"yaw_input", "yaw_head", "pitch_input", "pitch_head"}


def test_e3_weight_matters_for_symmetric_not_impedance() -> None:
    """Fig. 21: the symmetric law's increase is several times the impedance law's."""
    m = result("E3")["metrics"]
    for law in ("symmetric", "impedance"):
        assert set(m[law]) >= {"without_weight_N", "with_weight_N"}
    inc_sym = m["symmetric"]["with_weight_N"] - m["symmetric"]["without_weight_N"]
    inc_imp = m["impedance"]["with_weight_N"] - m["impedance"]["without_weight_N"]
    assert inc_sym > 0.2
    assert inc_sym > 5 * abs(inc_imp)
    assert m["symmetric"]["without_weight_N"] > m["impedance"]["without_weight_N"]


def test_e4_overshoot_is_reported_per_axis() -> None:
    r = result("E4")
    over = r["metrics"]["max_overshoot_mm"]
    assert set(over) == {"x", "y", "z"}
    assert r["paper"]["max_overshoot_mm"] == {"x": 11.6, "y": 21.9, "z": 26.8}
    # Same order of magnitude as the paper's real arm: millimetres, not metres.
    for v in over.values():
        assert 0.0 <= v < 100.0


@pytest.mark.parametrize("name", ["E2", "E5"])
def test_wall_tracing_metrics(name: str) -> None:
    m = result(name)["metrics"]
    for law in LAWS3:
        assert set(m[law]) >= {"operational_force_rms_N", "wall_force_rms_N", "force_tracking_rms_N"}
        assert m[law]["wall_force_rms_N"] > 0.5  # the slave really traced the wall
    _finite(m)
    # Symmetric: the operation itself requires a large force (Fig. 20a).
    assert m["symmetric"]["operational_force_rms_N"] > m["impedance"]["operational_force_rms_N"]
    assert m["impedance"]["force_tracking_rms_N"] < m["symmetric"]["force_tracking_rms_N"]


def test_results_are_json_without_nan() -> None:
    for name in ("E1", "E3"):
        text = json.dumps(result(name), allow_nan=False)
        assert json.loads(text)["experiment"] == name


def test_cli_json_prints_one_object() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "telesar", "experiment", "E4", "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    obj = json.loads(out.stdout)
    assert obj["experiment"] == "E4"
    assert set(obj) >= {"experiment", "metrics", "paper"}
    assert set(obj["metrics"]["max_overshoot_mm"]) == {"x", "y", "z"}


def test_cli_all_is_keyed_by_name(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(
        registry, "run", lambda name: {"experiment": name, "metrics": {"x": 1.0}, "paper": {}}
    )
    assert cli.main(["experiment", "all", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert sorted(obj) == ["E1", "E2", "E3", "E4", "E5", "E6"]  # E7, a sweep, runs by name
    assert obj["E2"]["experiment"] == "E2"


def test_cli_table_and_unknown_name(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(
        registry,
        "run",
        lambda name: {
            "experiment": name,
            "metrics": {"impedance": {"y": 2.5}},
            "paper": {"impedance": {"y": 3.0}},
        },
    )
    assert cli.main(["experiment", "E3"]) == 0
    text = capsys.readouterr().out
    assert "impedance.y" in text and "2.5" in text and "3" in text
    assert cli.main(["experiment", "E9"]) == 2
    err = capsys.readouterr().err
    assert "E9" in err and "E1" in err and "all" in err


def test_e7_contract(monkeypatch: pytest.MonkeyPatch) -> None:
    """E7's map is keyed metrics[law][tool][delay_ms][wall] with stable, peak_force_N,
    energy_generated_J (runs cut to 50 ms here: the physics is in test_passivity.py)."""
    from dataclasses import replace

    from telesar.experiments import stability

    monkeypatch.setattr(
        stability, "run_many", lambda specs: [stability.contact_run(replace(s, duration=0.05)) for s in specs]
    )
    m = registry.run("E7")["metrics"]
    assert set(m) == {"symmetric", "force_feedback", "impedance", "symmetric_high_gain"}
    assert set(m["force_feedback"]) == {"none", "tdpa", "wave"} and set(m["impedance"]) == {"none", "tdpa"}
    for tools in m.values():
        for by_delay in tools.values():
            assert list(by_delay) == ["0", "10", "50", "100", "200", "400"]
            for by_wall in by_delay.values():
                assert set(by_wall) == {"soft", "paper", "stiff"}
                for cell in by_wall.values():
                    assert isinstance(cell["stable"], bool)
                    assert math.isfinite(cell["peak_force_N"]) and cell["energy_generated_J"] >= 0
