"""Save and restore the complete state of a session (the Python engine), as bytes
(long because the capture, its encoding and the restore of every part of the state stay together).

A recording starts from such a snapshot, so its replay and its playback cost what the
recording lasts, bit for bit: restoring the blob into a session built from the same
configuration and stepping it gives the same numbers as the original run.

What is saved:
- both worlds' MjData: the integration state (`mj_getState` with mjSTATE_INTEGRATION:
  time, qpos, qvel, act, warm start, ctrl, applied forces, mocap, ...) and every
  fixed-size array of the MjData besides, because a tick reads quantities that the last
  `mj_step` computed *before* it integrated (sensors, site poses, body velocities), which
  `mj_forward` on the restored state would not reproduce;
- the session's own state: tick counters, status (fault, e-stop, operator watchdog), the
  law and its parameters, the bumpless-switch blend, the aligner, the channel's frames in
  flight, the operator's goal/target/filter, the F/T filters, the safety layers' timers,
  the swivel-IK reference and filter, the last torques, and the noise generator.
Not saved: the telemetry ring buffer (an output; it restarts empty), listeners, the
recorder, the runner's pause flag and the attached driver (live clients, not physics).

Blob format (versioned): a NumPy `.npz` archive whose member `meta` is UTF-8 JSON
({"format": FORMAT, "version": VERSION, ...}) and whose other members are the arrays the
JSON refers to by name (Python floats round-trip through JSON exactly); the network channel
and the passivity tools go in as pickles read back by an unpickler that admits only
telesar's and numpy's classes.

A session ticked by the compiled engine (issue 7: `session._engine`) keeps its state in C;
`save` and `restore` then hand over to that engine's own blob (`telesar.engine.state_io`
save_state/load_state, told apart by its magic), so a recording holds whichever the
session runs on and is replayed by a session of the same configuration (same engine).
"""

from __future__ import annotations

import contextlib
import io
import json
import pickle
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from telesar import safe_pickle
from telesar.control import registry
from telesar.control.base import SideController
from telesar.errors import StateError

if TYPE_CHECKING:
    from telesar.sim.session import Session
    from telesar.sim.world import World

Array = np.ndarray

FORMAT = "telesar.session_state"
#: Bumped when the layout of the blob changes; `restore` refuses other versions.
#: 2: the network channel and the passivity tools (issue 10). 3: the robot head (issue 9).
VERSION = 3

_SPEC = int(mujoco.mjtState.mjSTATE_INTEGRATION)

#: Session attributes saved as they are (floats, ints, strings, None, arrays, tuples).
_SESSION = (
    "tick",
    "total_ticks",
    "fault",
    "estopped",
    "tau_m",
    "tau_s",
    "saturated",
    "theta3",
    "_theta3_prev",
    "theta3d",
    "phi_measured",
    "operator_q",
    "_operator_q",
    "_blend_left",
)
#: The operator watchdog's state and the tick of the last operator input (its driver is a
#: live client, not state: a replay applies the logged freeze/damp inputs instead).
_WATCHDOG = ("state", "seen")
_OPERATOR = (
    "goal_p",
    "goal_R",
    "goal_swivel",
    "p",
    "R",
    "swivel",
    "v",
    "w",
    "swivel_rate",
    "scripted",
    "engaged",
    "wrench",
    "max_speed",
)
_ALIGNER = ("active", "duration", "elapsed", "_x0", "_R0")
_SAFETY = ("_tick", "pinned", "saturated")
#: MjData integer fields that later steps read (sleep bookkeeping); the rest are outputs.
_DATA_INTS = ("nbody_awake", "ntree_awake", "nv_awake", "nparent_awake")


class _Packer:
    """Turns a tree of values into JSON plus named arrays (and back)."""

    def __init__(self, arrays: dict[str, Array] | None = None) -> None:
        self.arrays: dict[str, Array] = {} if arrays is None else arrays

    def pack(self, value: Any) -> Any:
        if isinstance(value, np.ndarray):
            key = f"a{len(self.arrays)}"
            self.arrays[key] = np.array(value)
            return {"$a": key}
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, tuple):
            return {"$t": [self.pack(v) for v in value]}
        if isinstance(value, list):
            return [self.pack(v) for v in value]
        if isinstance(value, dict):
            return {"$d": {str(k): self.pack(v) for k, v in value.items()}}
        if value is None or isinstance(value, (bool, int, float, str)):
            return value
        raise TypeError(f"cannot save a {type(value).__name__} in a session state")

    def unpack(self, value: Any) -> Any:
        if isinstance(value, dict):
            if "$a" in value:
                return np.array(self.arrays[value["$a"]])
            if "$t" in value:
                return tuple(self.unpack(v) for v in value["$t"])
            return {k: self.unpack(v) for k, v in value["$d"].items()}
        if isinstance(value, list):
            return [self.unpack(v) for v in value]
        return value


def _attrs(obj: Any, names: tuple[str, ...], p: _Packer) -> dict[str, Any]:
    return {n: p.pack(getattr(obj, n)) for n in names}


def _set_attrs(obj: Any, saved: dict[str, Any], p: _Packer) -> None:
    """Set attributes; arrays of the same shape are written in place, because other
    objects may hold views of them (the state guard watches live MjData views, for example)."""
    for name, packed in saved.items():
        value = p.unpack(packed)
        old = getattr(obj, name, None)
        if isinstance(value, np.ndarray) and isinstance(old, np.ndarray) and old.shape == value.shape:
            old[...] = value
        else:
            setattr(obj, name, value)


# -- MuJoCo ---------------------------------------------------------------------------------
def _data_arrays(data: mujoco.MjData) -> dict[str, Array]:
    out: dict[str, Array] = {}
    for name in dir(data):
        if name.startswith("_"):
            continue
        value = getattr(data, name, None)
        if isinstance(value, np.ndarray):
            out[name] = value
    return out


def _save_world(w: World, p: _Packer) -> dict[str, Any]:
    m, d = w.model, w.data
    state = np.empty(mujoco.mj_stateSize(m, _SPEC))
    mujoco.mj_getState(m, d, state, _SPEC)
    return {
        "scene": w.scene,
        "spec": _SPEC,
        "state": p.pack(state),
        "arrays": {k: p.pack(v) for k, v in _data_arrays(d).items()},
        "ints": {k: int(getattr(d, k)) for k in _DATA_INTS if hasattr(d, k)},
        "warning": [[int(x.number), int(x.lastinfo)] for x in d.warning],
    }


def _restore_world(w: World, saved: dict[str, Any], p: _Packer) -> None:
    m, d = w.model, w.data
    if saved["scene"] != w.scene:
        raise StateError(f"the saved state is of scene {saved['scene']!r}, this session has {w.scene!r}")
    state = p.unpack(saved["state"])
    if state.size != mujoco.mj_stateSize(m, int(saved["spec"])):
        raise StateError(f"{w.scene}: the saved MuJoCo state does not fit this model")
    mujoco.mj_setState(m, d, state, int(saved["spec"]))
    live = _data_arrays(d)
    for name, packed in saved["arrays"].items():
        target = live.get(name)
        value = p.unpack(packed)
        # Arena arrays (contacts, constraint rows) change size with the contacts; the next
        # step recomputes them from the integration state, so a mismatch is skipped.
        if target is not None and target.shape == value.shape and target.flags.writeable:
            target[...] = value
    for name, value in saved["ints"].items():
        with contextlib.suppress(AttributeError):  # read-only: derived on the next step
            setattr(d, name, int(value))
    for stat, (number, lastinfo) in zip(d.warning, saved["warning"], strict=True):
        stat.number, stat.lastinfo = number, lastinfo


# -- controllers and channel frames -------------------------------------------------------------
def _controller_classes() -> dict[str, Any]:
    """Every SideController subclass by its module path (all share the base __init__)."""
    out: dict[str, Any] = {}
    todo: list[Any] = [SideController]
    while todo:
        cls = todo.pop()
        for sub in cls.__subclasses__():
            out[f"{sub.__module__}.{sub.__qualname__}"] = sub
            todo.append(sub)
    return out


def _class_path(c: SideController) -> str:
    return f"{type(c).__module__}.{type(c).__qualname__}"


_unpickle = safe_pickle.loads


# -- the session -------------------------------------------------------------------------------
ENGINE_MAGIC = b"TSENGINE"  # the compiled engine's blobs start with it


@dataclass(frozen=True)
class SavedState:
    """A session's complete state copied under its lock, not yet serialised: `encode()`
    gives the blob (`save`) and may run in any thread later (a recording's writer does)."""

    blob: bytes | None = None  # the compiled engine's (raw copies already)
    meta: dict[str, Any] | None = None  # the Python engine's: the JSON part ...
    arrays: dict[str, Array] | None = None  # ... and the arrays it names (copies)

    def encode(self) -> bytes:
        if self.blob is not None:
            return self.blob
        assert self.meta is not None and self.arrays is not None
        buf = io.BytesIO()
        members: dict[str, Any] = {
            "meta": np.frombuffer(json.dumps(self.meta, allow_nan=True).encode(), np.uint8)
        }
        members.update(self.arrays)
        np.savez_compressed(buf, *(), **members)
        return buf.getvalue()


def save(session: Session) -> bytes:
    """The session's complete state as a versioned blob (call with the lock held)."""
    return capture(session).encode()


def capture(session: Session) -> SavedState:
    """Copy the session's complete state (call with the lock held): the compiled engine's
    raw bytes, or the Python engine's values and array copies; no serialisation."""
    engine = getattr(session, "_engine", None)
    if engine is not None:
        from telesar.engine.state_io import save_state

        return SavedState(blob=bytes(save_state(engine)))
    s, p = session, _Packer()
    rig = s.rig
    blend = None
    if s._blend_from is not None:
        blend = [{"class": _class_path(c), "params": p.pack(dict(c.params))} for c in s._blend_from]
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "scenario": rig.scenario,
        "axes": s.config.axes,
        "law": s.law.name,
        "params": p.pack(dict(s.params)),
        "environment": dict(s.env.__dict__),
        "session": _attrs(s, _SESSION, p),
        "watchdog": _attrs(s.watchdog, _WATCHDOG, p),
        "good": [[p.pack(w[4]), p.pack(w[5])] for w in s.guard._watch],  # the last finite state
        "blend_from": blend,
        "rng": s.rng.bit_generator.state,
        "operator": _attrs(s.operator, _OPERATOR, p),
        "aligner": _attrs(s.aligner, _ALIGNER, p),
        "safety": [_attrs(layer, _SAFETY, p) for layer in s.safety],
        "ft": [
            {
                "y": p.pack(side.ft.filter.y),
                "primed": side.ft.filter.primed,
                "last_true": p.pack(side.ft.last_true),
            }
            for side in (rig.master, rig.slave)
        ],
        # The channel (network model: frames in flight, loss and delay schedule, its rng) and
        # the passivity tools (issue 10) are plain Python objects of telesar and numpy:
        # pickled, and read back by an unpickler that admits only those modules.
        "channel": p.pack(np.frombuffer(pickle.dumps(s.channel.__dict__), np.uint8)),
        "passivity": p.pack(np.frombuffer(pickle.dumps(s.passivity.__dict__), np.uint8)),
        "worlds": [_save_world(w, p) for w in rig.worlds],
        "head": None if s.head is None else s.head.state(),
    }
    # `meta` holds only fresh values (packed copies, JSON scalars) and every array is a copy
    # (`_Packer.pack`): nothing in it changes when the session ticks on.
    return SavedState(meta=meta, arrays=p.arrays)


def describe(blob: bytes) -> dict[str, Any]:
    """The blob's header: format, version, scenario, axes, law, tick counters."""
    meta, _ = _load(blob)
    sess = meta["session"]
    return {
        "format": meta["format"],
        "version": meta["version"],
        "scenario": meta["scenario"],
        "axes": meta["axes"],
        "law": meta["law"],
        "tick": sess["tick"],
        "total_ticks": sess["total_ticks"],
        "bytes": len(blob),
    }


def _load(blob: bytes) -> tuple[dict[str, Any], _Packer]:
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
    except (OSError, ValueError, KeyError) as exc:
        raise StateError(f"not a telesar session state ({exc})") from None
    if meta.get("format") != FORMAT:
        raise StateError(f"not a telesar session state (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise StateError(
            f"session state version {meta.get('version')!r}; this telesar reads version {VERSION}"
        )
    return meta, _Packer(arrays)


def restore(session: Session, blob: bytes) -> None:
    """Put a saved state into `session`, which must have the same scenario and axes
    (StateError otherwise; nothing changes). Call with the lock held."""
    s = session
    engine = getattr(session, "_engine", None)
    if blob.startswith(ENGINE_MAGIC) or engine is not None:
        if engine is None or not blob.startswith(ENGINE_MAGIC):
            raise StateError(
                "the saved state is of the other engine (compiled vs python): replay it with the engine it "
                "was recorded with (the recording's configuration names it)"
            )
        from telesar.engine.state_io import load_state

        try:
            load_state(engine, blob)
        except ValueError as exc:
            raise StateError(str(exc)) from None
        return
    meta, p = _load(blob)
    if meta["scenario"] != s.rig.scenario or meta["axes"] != s.config.axes:
        raise StateError(
            f"the saved state is of scenario {meta['scenario']!r}, axes {meta['axes']!r}; "
            f"this session has {s.rig.scenario!r}, {s.config.axes!r}"
        )
    if [w["scene"] for w in meta["worlds"]] != [w.scene for w in s.rig.worlds]:
        raise StateError("the saved state's worlds do not match this session's")
    law = registry.load(meta["law"])
    classes = _controller_classes()
    blend = meta["blend_from"]
    if blend is not None and any(b["class"] not in classes for b in blend):
        raise StateError(f"unknown controller class in the saved state: {[b['class'] for b in blend]}")

    from telesar.sim.config import Environment

    s.env = Environment(**meta["environment"])
    s.rig.apply_environment(s.env)
    s.law = law
    s.params = {k: np.asarray(v, float) for k, v in p.unpack(meta["params"]).items()}
    s.controllers = s._make_controllers(law, s.params)
    if blend is None:
        s._blend_from = None
    else:
        sides = (s.rig.master, s.rig.slave)
        m, sl = (
            classes[b["class"]](side.model, side.task, p.unpack(b["params"]), side.ctx)
            for b, side in zip(blend, sides, strict=True)
        )
        s._blend_from = (m, sl)
    _set_attrs(s, meta["session"], p)
    _set_attrs(s.watchdog, meta["watchdog"], p)
    for watch, (q, v) in zip(s.guard._watch, meta["good"], strict=True):
        watch[4][...], watch[5][...] = p.unpack(q), p.unpack(v)
    s.rng.bit_generator.state = meta["rng"]
    _set_attrs(s.operator, meta["operator"], p)
    _set_attrs(s.aligner, meta["aligner"], p)
    for layer, saved in zip(s.safety, meta["safety"], strict=True):
        _set_attrs(layer, saved, p)
    for side, ft in zip((s.rig.master, s.rig.slave), meta["ft"], strict=True):
        side.ft.filter.y[...] = p.unpack(ft["y"])
        side.ft.filter.primed = bool(ft["primed"])
        side.ft.last_true = p.unpack(ft["last_true"])
    s.channel.__dict__.update(_unpickle(p.unpack(meta["channel"]).tobytes()))
    s.passivity.__dict__.update(_unpickle(p.unpack(meta["passivity"]).tobytes()))
    s.passivity.attach(s.controllers)  # the new controllers get the restored tool's hooks
    if s.head is not None and meta["head"] is not None:
        s.head.set_state(meta["head"])  # before the worlds: the baseline writes the model
    for w, saved in zip(s.rig.worlds, meta["worlds"], strict=True):
        _restore_world(w, saved, p)
    s.telemetry.clear()
