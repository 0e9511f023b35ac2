"""The compiled engine's whole state in and out, as bytes (`save_state`, `load_state`):
a recording can start from it and a session can move between workers."""

from __future__ import annotations

import base64
import ctypes
import json
from typing import Any

import numpy as np

from telesar.control.force_feedback import ForceFeedbackMaster
from telesar.control.impedance import ImpedanceSide
from telesar.control.passivity import PassivitySettings
from telesar.control.symmetric import SymmetricMaster
from telesar.engine.compiled import CompiledEngine

_ARM_POINTERS = ("m", "d", "pm", "pd")
_POINTERS = ("wm", "wd", "ring", "deliver", "tel_buf", "noise", "pa_tel_buf")
_BLOB_MAGIC = b"TSENGINE1\n"


def _law_of(controller: Any) -> str:
    for law, classes in (
        ("impedance", (ImpedanceSide,)),
        ("symmetric", (SymmetricMaster,)),
        ("force_feedback", (ForceFeedbackMaster,)),
    ):
        if isinstance(controller, classes):
            return law
    raise ValueError(f"no law of controller {type(controller).__name__}")


def save_state(engine: CompiledEngine) -> bytes:
    """The engine's whole state as bytes: the C struct (both arms' filters, safety layers,
    operator, swivel, channel, aligner, blend, counters), the channel ring, both worlds'
    MjData (exact: header, buffer, used arena), the rng and the Python-side inputs in force
    (law and parameters, environment, e-stop, fault, operator watchdog). Telemetry history
    is not part of it (its count is)."""
    s = engine.session
    engine.sync_in(full=True)
    lib, st = engine.lib, engine.state
    raw = ctypes.string_at(ctypes.addressof(st), ctypes.sizeof(st))
    worlds = []
    for w in s.rig.worlds:
        need = lib.ts_save_data(w.data._address, None, 0)
        buf = ctypes.create_string_buffer(need)
        lib.ts_save_data(w.data._address, buf, need)
        worlds.append(buf.raw)
    blend = s._blend_from
    head = {
        "struct": len(raw),
        "ring": engine.ring.nbytes,
        "worlds": [len(b) for b in worlds],
        "rng": s.rng.bit_generator.state,
        "law": s.law.name,
        "params": {k: v.tolist() for k, v in s.params.items()},
        "blend": None
        if blend is None
        else [_law_of(blend[0]), {k: v.tolist() for k, v in blend[0].params.items()}],
        "environment": dict(s.env.__dict__),
        "fault": s.fault,
        "operator_state": s.operator_state,
        "driver_seen": s.watchdog.seen - s.total_ticks,
        "head": None if s.head is None else s.head.state(),  # issue 9: its servo is in the MJCF
        # The passivity tool (issue 10): its settings; its state is in the struct.
        "passivity": {"law": s.passivity.law, **s.passivity.settings.as_dict()},
        # The network model: the channel's settings, link histories and counters (its frames
        # are in the struct and the ring).
        "network": base64.b64encode(engine.network_state()).decode(),
    }
    text = json.dumps(head).encode()
    return b"".join([_BLOB_MAGIC, len(text).to_bytes(8, "little"), text, raw, engine.ring.tobytes(), *worlds])


def load_state(engine: CompiledEngine, blob: bytes) -> None:
    """Restore a `save_state` blob into this engine's session (same scenario and axes):
    the next ticks are bit for bit those that followed the save."""
    from telesar.control import registry
    from telesar.sim.config import Environment

    if not blob.startswith(_BLOB_MAGIC):
        raise ValueError("not a telesar engine state")
    pos = len(_BLOB_MAGIC)
    size = int.from_bytes(blob[pos : pos + 8], "little")
    pos += 8
    head = json.loads(blob[pos : pos + size])
    pos += size
    s, st, lib = engine.session, engine.state, engine.lib
    if head["struct"] != ctypes.sizeof(st):
        raise ValueError("engine state of another layout")
    if head["ring"] != engine.ring.nbytes:  # the network model's ring, or another delay line
        engine._net_ring(head["ring"] // engine.ring[:, :1].nbytes)
    if len(head["worlds"]) != len(s.rig.worlds):
        raise ValueError("engine state of another scenario")
    raw = blob[pos : pos + head["struct"]]
    pos += head["struct"]
    ring = blob[pos : pos + head["ring"]]
    pos += head["ring"]
    # Python-side inputs first (the environment writes the plant model and mocap data).
    s.env = Environment(**head["environment"])
    s.rig.apply_environment(s.env)
    law = registry.load(head["law"])
    s.law, s.params = law, law.validate(head["params"])
    s.controllers = s._make_controllers(law, s.params)
    if s.head is not None and head.get("head") is not None:
        s.head.set_state(head["head"])
    tool = head["passivity"]
    s.passivity.configure(tool["law"], PassivitySettings(tool["tool"], float(tool["wave_b"])))
    s.passivity.attach(s.controllers)  # its meters and memory: from the struct (sync_out)
    if head["blend"] is None:
        s._blend_from = None
    else:
        old = registry.load(head["blend"][0])
        s._blend_from = s._make_controllers(old, old.validate(head["blend"][1]))
    # The struct, keeping this engine's own pointers.
    keep_arm = [{k: getattr(st.arm[i], k) for k in _ARM_POINTERS} for i in range(2)]
    keep = {k: getattr(st, k) for k in _POINTERS if not k.startswith("w")}
    keep_w = (list(st.wm), list(st.wd))
    ctypes.memmove(ctypes.addressof(st), raw, len(raw))
    for i in range(2):
        for k, v in keep_arm[i].items():
            setattr(st.arm[i], k, v)
    for k, v in keep.items():
        setattr(st, k, v)
    st.script, st.script_rows = None, 0  # an operator script is not part of the state (sim/script.py)
    for i in range(2):
        st.wm[i], st.wd[i] = keep_w[0][i], keep_w[1][i]
    engine.ring[...] = np.frombuffer(ring, dtype=np.float64).reshape(engine.ring.shape)
    for w, n in zip(s.rig.worlds, head["worlds"], strict=True):
        chunk = blob[pos : pos + n]
        pos += n
        if lib.ts_load_data(w.data._address, chunk, n) != 0:
            raise ValueError(f"{w.scene}: engine state of another model")
    s.rng.bit_generator.state = head["rng"]
    s.fault, s.estopped = head["fault"], bool(st.estopped)
    s.watchdog.state = head["operator_state"]
    s.watchdog.seen = st.total_ticks + int(head["driver_seen"])
    op, sv = s.operator, engine.sv
    op.goal_p, op.goal_R = sv["op_goal_p"].copy(), sv["op_goal_R"].reshape(3, 3).copy()
    op.goal_swivel, op.scripted, op.engaged = st.op_goal_swivel, bool(st.op_scripted), bool(st.op_engaged)
    al = s.aligner
    al.duration = st.align_duration
    nx = 1 if st.arm[1].task_kind == 1 else 3
    al._x0 = sv["align_x0"][:nx].copy()
    al._R0 = sv["align_R0"].reshape(3, 3).copy() if st.align_has_R0 else None
    engine._ctrl_src = engine._blend_src = None
    engine._deque_tail = None
    engine._deque_span = (0, 0)
    engine._marks_out = None
    if head.get("network") is not None:
        engine.network_restore(base64.b64decode(head["network"]))
    engine.sync_out()  # the Python objects (and channel) now mirror the restored state
