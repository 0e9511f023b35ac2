"""A network model (jitter and loss: sim/network.py) and a passivity tool (TDPA:
control/passivity.py) on at once in the compiled tick, against the Python reference.

Each was tested alone in the C tick; together the TDPA observers read the energies the
delivered frames carry, which the network model's ring (held frames, lost packets, a
jittered schedule) chooses, and the energy telemetry rows take the meters from the tool and
the ages and losses from the network model. Lockstep (both engines from the same state
every tick): torques and telemetry within 1e-9 relative (`lockstep`), and after every tick
the energy telemetry row, the tool's meters and the channel's counters, with the compiled
session on its C tick throughout; and 2 s free running through a live network on the
zero-delay line, tool switches and a reset.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from test_differential import Script, _close, lockstep
from test_network_compiled import JITTER_LOSS
from test_passivity_compiled import RIGS, STIFF, _meters_agree, _shake

from telesar.sim.session import ENERGY_FIELDS, Session, SessionConfig

engine = pytest.importorskip("telesar.engine")
if not engine.available():  # pragma: no cover - only without a C compiler at install
    pytest.skip(engine.unavailable_reason() or "", allow_module_level=True)

#: Jitter and loss on a 40 ms one-way delay (80 ms round trip: the delayed coupling
#: generates energy that TDPA takes out).
NETWORK = {**JITTER_LOSS, "delay_ms": 40}
TICKS = 360

CASES = [("dual", "impedance"), ("telesar", "force_feedback")]


def _checked(scenario: str) -> tuple[Any, dict[str, int]]:
    """`_shake`, and before each tick the compiled session's energy row, meters and channel
    counters against the reference's (called for the reference first); counts the compiled
    ticks that `supported()` let the C tick run."""
    script = _shake(scenario)
    ref: dict[str, Any] = {}
    ran = {"compiled": 0}

    def drive(k: int, s: Session) -> None:
        if k > 0:
            got = (s.energy_telemetry.window(1), s.passivity_state(), s.channel.stats(), s.channel.tick)
            if s.config.engine == "python":
                ref["got"] = got
            else:
                assert s._engine.supported() is None, s._engine.supported()
                ran["compiled"] += 1
                (row, meters, stats, tick), (rrow, rmeters, rstats, rtick) = got, ref["got"]
                for f in ENERGY_FIELDS:
                    _close(row[f], rrow[f], f"tick {k} energy telemetry {f}")
                    assert row[f].shape == rrow[f].shape == (1, 1), f"tick {k} {f}"
                _meters_agree(meters, rmeters, f"tick {k}")
                assert (stats, tick) == (rstats, rtick), f"tick {k}: {stats} != {rstats}"
        script(k, s)

    return drive, ran


@pytest.mark.parametrize(("scenario", "law"), CASES, ids=["-".join(c) for c in CASES])
def test_lockstep_jitter_loss_and_tdpa(scenario: str, law: str) -> None:
    cfg = replace(
        RIGS[scenario],
        law=law,
        params=STIFF.get(law, {}),
        network=NETWORK,
        passivity={"tool": "tdpa"},
        seed=3,
    )
    script, ran = _checked(scenario)
    ref, com = lockstep(cfg, script, TICKS)
    assert ran["compiled"] == TICKS - 1
    assert com._engine.supported() is None
    assert not com.channel.legacy and com.passivity.active
    _meters_agree(com.passivity_state(), ref.passivity_state(), "end")
    assert com.channel.stats() == ref.channel.stats()
    # Both features acted: packets lost, jittered ages, TDPA dissipating, observers >= 0.
    assert com.channel.stats()["to_slave"]["lost"] > 0 and com.channel.stats()["to_master"]["lost"] > 0
    w = com.energy_telemetry.window()
    assert len(np.unique(w["delay_to_slave_ms"][TICKS // 2 :])) > 1  # jitter: the age varies
    assert w["lost_to_slave"][-1, 0] == com.channel.stats()["to_slave"]["lost"]
    assert com.passivity_state()["dissipated_J"] > 1e-6
    assert min(w["W_m"].min(), w["W_s"].min()) >= -1e-12


def _free(config: SessionConfig, script: Script, ticks: int, batch: int = 50) -> Session:
    """`ticks` free running in batches (`script` before each), a compiled session on its
    C tick before every batch."""
    s = Session(replace(config, telemetry_seconds=ticks / 1000))
    for k in range(0, ticks, batch):
        script(k, s)
        if s.config.engine == "compiled":
            assert s._engine.supported() is None, (k, s._engine.supported())
        s.step(min(batch, ticks - k))
    return s


def test_free_running_live_network_under_tdpa_and_tool_switches() -> None:
    """TDPA on the zero-delay line, a network set live (the frames held are the last ones
    sent, stamped with their energy), the meter alone, TDPA again, a reset: 2 s free
    running, telemetry and energy rows within 1e-6 relative, the counters exact."""
    home: dict[int, np.ndarray] = {}

    def drive(k: int, s: Session) -> None:
        if k % 150 == 0:  # the goal back and forth (stiff gains, 80 ms round trip: energy)
            p0 = home.setdefault(id(s), s.operator.p.copy())
            d = np.array([0.05, -0.04, 0.04]) * (1 - 2 * (k // 150 % 2))
            s.set_operator_goal(p0 + d, [1.0, 0.0, 0.0, 0.0], s.operator.swivel)
        if k == 300:
            s.set_network(NETWORK)
        if k == 900:
            s.set_passivity({"tool": "meter"})
        if k == 1200:
            s.set_passivity({"tool": "tdpa"})
        if k == 1600:
            s.reset()
            home.pop(id(s))

    cfg = replace(RIGS["dual"], params=STIFF["impedance"], passivity={"tool": "tdpa"}, seed=5)
    a, b = (_free(replace(cfg, engine=e), drive, 2000) for e in ("python", "compiled"))
    pairs = (
        (a.telemetry.window(), b.telemetry.window()),
        (a.energy_telemetry.window(), b.energy_telemetry.window()),
    )
    for wa, wb in pairs:
        assert wa.keys() == wb.keys()
        for f in wa:
            _close(wb[f], wa[f], f, rtol=1e-6)  # free running: rounding differences grow
    assert a.channel.stats() == b.channel.stats() and a.channel.tick == b.channel.tick
    assert not b.channel.legacy and b.passivity.active and b.channel.stats()["to_slave"]["lost"] > 0
    _meters_agree(b.passivity_state(), a.passivity_state(), "end")
    assert b.passivity_state()["energy_in_master_J"] != 0.0  # the meters ran after the reset
