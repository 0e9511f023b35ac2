"""The Foxglove channels of a recording decode against their published schemas.

The schemas are protobuf FileDescriptorSets (as the foxglove-sdk publishes them). The
decoder below reads the descriptor set and then the messages by field number, with no
generated code, so a message that does not match its schema fails here."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from telesar.recording.queued import start_recording
from telesar.sim.session import Session, SessionConfig

# -- a minimal protobuf reader driven by a FileDescriptorSet ------------------------------------
_SCALAR_WIRE = {1: 1, 2: 5, 3: 0, 4: 0, 5: 0, 6: 1, 7: 5, 8: 0, 13: 0, 14: 0, 15: 5, 16: 1, 17: 0, 18: 0}


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    out = shift = 0
    while True:
        b = buf[i]
        i += 1
        out |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return out, i


def _fields(buf: bytes) -> list[tuple[int, int, Any]]:
    """(field number, wire type, raw value) of each field of a message."""
    out, i = [], 0
    while i < len(buf):
        key, i = _varint(buf, i)
        num, wire = key >> 3, key & 7
        if wire == 0:
            val, i = _varint(buf, i)
        elif wire == 1:
            val, i = buf[i : i + 8], i + 8
        elif wire == 5:
            val, i = buf[i : i + 4], i + 4
        elif wire == 2:
            n, i = _varint(buf, i)
            val, i = buf[i : i + n], i + n
        else:
            raise ValueError(f"wire type {wire}")
        out.append((num, wire, val))
    return out


def _str(b: bytes) -> str:
    return b.decode()


def load_descriptors(fds: bytes) -> dict[str, dict[int, tuple[str, int, int, str]]]:
    """Message full name -> {field number: (name, label, type, type_name)}."""
    messages: dict[str, dict[int, tuple[str, int, int, str]]] = {}

    def message(buf: bytes, prefix: str) -> None:
        name, fields, nested = "", {}, []
        for num, _, val in _fields(buf):
            if num == 1:
                name = _str(val)
            elif num == 2:
                f = {n: v for n, _, v in _fields(val)}
                fields[f[3]] = (_str(f[1]), f.get(4, 1), f[5], _str(f.get(6, b"")))
            elif num == 3:
                nested.append(val)
        full = f"{prefix}.{name}"
        messages[full] = fields
        for n in nested:
            message(n, full)

    for num, _, file in _fields(fds):
        assert num == 1
        package = ""
        parts = _fields(file)
        for n, _, v in parts:
            if n == 2:
                package = _str(v)
        for n, _, v in parts:
            if n == 4:
                message(v, f".{package}" if package else "")
    return messages


def _scalar(ftype: int, wire: int, raw: Any) -> Any:
    if ftype == 1:
        return struct.unpack("<d", raw)[0]
    if ftype == 2:
        return struct.unpack("<f", raw)[0]
    if ftype == 8:
        return bool(raw)
    return raw


def decode(
    messages: dict[str, dict[int, tuple[str, int, int, str]]], name: str, buf: bytes
) -> dict[str, Any]:
    """A message as a dict; raises if a field is unknown to the schema or mistyped."""
    schema, out = messages[name], {}
    for num, wire, raw in _fields(buf):
        fname, label, ftype, tname = schema[num]  # KeyError: not in the schema
        if ftype == 11:
            assert wire == 2
            value: Any = decode(messages, tname, raw)
        elif ftype == 9:
            value = _str(raw)
        elif ftype == 12:
            value = raw
        elif wire == 2 and label == 3:  # packed repeated scalars
            values, step = [], {1: 8, 5: 4}.get(_SCALAR_WIRE[ftype])
            assert step, "packed varints are not used by these schemas"
            for k in range(0, len(raw), step):
                values.append(_scalar(ftype, _SCALAR_WIRE[ftype], raw[k : k + step]))
            out.setdefault(fname, []).extend(values)
            continue
        else:
            assert wire == _SCALAR_WIRE[ftype], (name, fname, wire, ftype)
            value = _scalar(ftype, wire, raw)
        if label == 3:
            out.setdefault(fname, []).append(value)
        else:
            out[fname] = value
    return out


# -- the test -----------------------------------------------------------------------------------
def test_foxglove_channels_decode_against_their_schemas(tmp_path: Path) -> None:
    s = Session(SessionConfig(scenario="telesar"))
    s.step(100)
    t0 = 1_800_000_000.0  # the wall clock when recording starts [s]
    rec = start_recording(s, str(tmp_path / "fox.mcap"), clock=lambda: t0)
    s.set_operator_goal(s.snapshot().target_position + [0.03, 0, 0], [1, 0, 0, 0], s.operator.swivel)
    s.step(200)
    s.set_environment(wall=False)  # the wall goes: a new /scene without it
    s.step(10)
    s.stop_recording()

    with open(rec.path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {sid: sc for sid, sc in summary.schemas.items()}
        by_topic: dict[str, list[Any]] = {}
        for schema, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append((schema, channel, message))

    assert {sc.name for sc in schemas.values()} >= {
        "foxglove.FrameTransforms",
        "foxglove.SceneUpdate",
        "foxglove.JointStates",
    }
    decoded: dict[str, list[dict[str, Any]]] = {}
    for topic in ("/tf", "/scene", "/joints/master", "/joints/slave"):
        items = by_topic[topic]
        schema, channel, _ = items[0]
        assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
        descriptors = load_descriptors(schema.data)
        decoded[topic] = [decode(descriptors, f".{schema.name}", m.data) for _, _, m in items]

    # Log time: the wall clock at the start plus sim time since; the sim tick in each message.
    states = [json.loads(m.data) for _, _, m in by_topic["/telesar/state"]]
    for (_, _, m), st in zip(by_topic["/telesar/state"], states, strict=True):
        assert m.log_time == int(t0 * 1e9) + (st["tick"] - 100) * 1_000_000
    assert len(decoded["/tf"]) == len(states) >= 20

    # /tf: every body of both worlds, under its site; the last pose is the slave's last.
    last = decoded["/tf"][-1]["transforms"]
    frames = {t["child_frame_id"]: t for t in last}
    remote = s.rig.remote
    names = [remote.model.body(b).name for b in range(1, remote.model.nbody)]
    for b, name in enumerate(names, start=1):
        t = frames[f"remote/{name}"]
        assert t["parent_frame_id"] == "remote"
        got = [t["translation"].get(k, 0.0) for k in ("x", "y", "z")]
        np.testing.assert_allclose(got, remote.data.xpos[b], atol=1e-12)
    assert frames["remote"]["parent_frame_id"] == "world"
    assert frames["remote"]["translation"]["y"] == -1.2

    # /scene: entities on those frames, with the arms' geoms.
    entities = decoded["/scene"][0]["entities"]
    assert {e["frame_id"] for e in entities} <= set(frames) | {"operator", "remote"}
    assert sum(len(e.get("cylinders", [])) for e in entities) >= 9
    assert len(decoded["/scene"]) == 2
    cubes = [sum(len(e.get("cubes", [])) for e in u["entities"]) for u in decoded["/scene"]]
    assert cubes[1] < cubes[0]  # the wall's box is gone
    # /joints: the slave's 7 joints with position, velocity and effort (torque).
    joints = decoded["/joints/slave"][-1]["joints"]
    assert [j["name"] for j in joints] == list(s.rig.slave.model.joint_names)
    np.testing.assert_allclose([j.get("position", 0.0) for j in joints], states[-1]["q_s"], atol=0)
    # /telesar/forces: plottable scalars.
    forces = json.loads(by_topic["/telesar/forces"][-1][2].data)
    assert forces["F_e"]["fx"] == states[-1]["F_e"][0]


def test_length_limit_stops_the_recording_with_a_reason(tmp_path: Path) -> None:
    s = Session(SessionConfig(scenario="dual_master"))
    rec = start_recording(s, str(tmp_path / "short.mcap"), max_seconds=0.2)
    s.step(500)
    assert rec.closed and rec.stop_reason is not None and "0.2 s" in rec.stop_reason
    assert s.snapshot().recording is None
    rec.close()  # its writer thread finishes the file (the server's manager does this on its next sync)
    from telesar.recording import reader

    data = reader.read(rec.path)
    assert data.complete and data.events[-1]["kind"] == "limit"
    assert max(st["tick"] for st in data.states) <= 200
