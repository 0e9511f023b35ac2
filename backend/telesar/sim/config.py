"""What defines a session: `SessionConfig` (scenario, law, seed, sensor noise, ...) and the
remote-site options `Environment`, with their JSON form (a recording stores it)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from telesar.sim.operator import HandImpedance


@dataclass
class Environment:
    """Remote-site options: the wall (on/off, `wall_x`: x [m] of its face in the slave's
    shoulder frame; dual_master: the virtual slave's task frame), the 0.5 kg forearm weight
    and the handshake partner (telesar only)."""

    wall: bool = True
    wall_x: float = 0.49
    forearm_weight: bool = False
    partner: bool = False


@dataclass
class SessionConfig:
    """Everything that defines a session; `seed` makes the noise reproducible."""

    scenario: str = "telesar"
    law: str = "impedance"
    params: dict[str, Any] | None = None
    seed: int = 0
    axes: str = "all"
    environment: Environment = field(default_factory=Environment)
    ft_cutoff_hz: float = 100.0
    ft_noise: tuple[float, float] = (0.0, 0.0)  # std [N], [N m]
    accel_noise: float = 0.0  # std [m/s^2]
    accel_bias: float = 0.0  # [m/s^2]
    channel_delay_ticks: int = 0
    hand: HandImpedance = field(default_factory=HandImpedance)
    smoothing_hz: float = 3.0
    telemetry_seconds: float = 10.0
    operator_timeout: float = 1.0  # [s] without operator input before the master holds
    record_every: int = 10  # ticks between recorded states (10 = 100 Hz)
    # -- network and passivity (telesar.sim.network, telesar.control.passivity) --
    network: dict[str, Any] | None = None  # None: channel_delay_ticks each way, else settings
    passivity: dict[str, Any] | None = None  # {"tool": ..., "wave_b": ...}; None: no tool
    # "compiled" (the C tick, default where it is built) or "python" (the reference tick).
    engine: str = field(default_factory=lambda: _default_engine())


# -- engine selection (issue 7) ---------------------------------------------------------------
ENGINES = ("compiled", "python")


def _default_engine() -> str:
    """The compiled engine where it is built and loads, else the Python one."""
    from telesar.engine.library import available

    return "compiled" if available() else "python"


def config_to_dict(config: SessionConfig) -> dict[str, Any]:
    """A JSON-ready description of a session configuration."""
    out = asdict(config)
    out["params"] = (
        None
        if config.params is None
        else {k: np.asarray(v, float).tolist() for k, v in config.params.items()}
    )
    out["ft_noise"] = list(config.ft_noise)
    return out


def config_from_dict(data: Mapping[str, Any]) -> SessionConfig:
    """The inverse of `config_to_dict`."""
    d = dict(data)
    d["environment"] = Environment(**d.get("environment", {}))
    d["hand"] = HandImpedance(**d.get("hand", {}))
    d["ft_noise"] = tuple(d.get("ft_noise", (0.0, 0.0)))
    known = SessionConfig.__dataclass_fields__
    return SessionConfig(**{k: v for k, v in d.items() if k in known})
