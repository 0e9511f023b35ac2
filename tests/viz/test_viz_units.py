"""Pure pieces of the viewer: geom meshes against MuJoCo's sizes, quaternion helpers against
MuJoCo's, site poses from body poses, the ghost's link rotation, the synced GUI state and
the status line."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from telesar.paths import model_path
from telesar.sim.session import Session
from telesar.viz.overlays import align_z
from telesar.viz.scene import geom_mesh, quat_mul, quat_rotate, site_pose
from telesar.viz.state import APPLY_TICKS, Synced
from telesar.viz.viewer import format_status, sim_time_of_status

SCENES = [
    ("telesar_master", "scene_operator.xml"),
    ("telesar_slave", "scene_remote.xml"),
    ("telesar_master", "scene_dual.xml"),
]


@pytest.mark.parametrize(("robot", "scene"), SCENES)
def test_geom_meshes_have_the_mjcf_extents(robot: str, scene: str) -> None:
    model = mujoco.MjModel.from_xml_path(str(model_path(robot, scene)))
    checked = set()
    for g in range(model.ngeom):
        mesh = geom_mesh(model, g)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            assert mesh is None
            continue
        assert mesh is not None, f"geom {g} type {model.geom_type[g]} not drawn"
        center, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        lo, hi = mesh.bounds
        # Tessellated round surfaces sit inside the true surface by < 2 %.
        np.testing.assert_allclose((hi - lo) / 2, half, rtol=0.02, atol=1e-9)
        np.testing.assert_allclose((hi + lo) / 2, center, atol=1e-9)
        checked.add(int(model.geom_type[g]))
    assert {mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER} <= checked


def test_quaternion_helpers_match_mujoco() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = rng.normal(size=4), rng.normal(size=4)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        v = rng.normal(size=3)
        ab, av = np.zeros(4), np.zeros(3)
        mujoco.mju_mulQuat(ab, a, b)
        mujoco.mju_rotVecQuat(av, v, a)
        np.testing.assert_allclose(quat_mul(a, b), ab, atol=1e-12)
        np.testing.assert_allclose(quat_rotate(a, v), av, atol=1e-12)


def test_wrist_site_from_snapshot_bodies_matches_mujoco() -> None:
    session = Session()
    session.step(50)
    snap = session.snapshot()
    for side in (session.rig.master, session.rig.slave):
        world = side.binding.world
        xpos, xquat = snap.bodies[world.scene]
        p, _ = site_pose(world.model, side.binding.wrist_site, xpos, xquat)
        np.testing.assert_allclose(p, side.binding.wrist_pose()[0], atol=1e-9)


@pytest.mark.parametrize("d", [(0, 0, 1), (0, 0, -1), (1, 0, 0), (0.3, -0.5, 0.2)])
def test_align_z_turns_z_onto_the_direction(d: tuple[float, float, float]) -> None:
    v = np.asarray(d, float)
    q = align_z(v)
    np.testing.assert_allclose(quat_rotate(q, np.array([0.0, 0.0, 1.0])), v / np.linalg.norm(v), atol=1e-12)


def test_synced_shows_the_request_until_the_snapshot_applies_it() -> None:
    s: Synced[int] = Synced()
    assert s.resolve(1, tick=10) == 1  # first push
    assert s.resolve(1, tick=11) is None  # nothing changed: no push
    s.request(5, tick=20)
    assert s.resolve(1, tick=20) == 5  # the stale snapshot does not win
    assert s.resolve(1, tick=20 + APPLY_TICKS - 1) is None
    assert s.resolve(5, tick=20 + APPLY_TICKS) is None  # applied: still 5, no push
    assert s.resolve(7, tick=30) == 7  # a change made elsewhere shows
    s.invalidate()
    assert s.resolve(7, tick=31) == 7  # forced re-push (a rejected edit is reverted)
    s.request(9, tick=40)
    s.drop_requests()  # a reset dropped the queue
    assert s.resolve(7, tick=0) is None


def test_status_line_carries_sim_time_and_runner_stats() -> None:
    snap = Session().snapshot()
    stats = {"rtf": 0.98, "overruns": 2, "slipped_ticks": 0, "lateness_ms": {"p50": 0.1, "p99": 0.35}}
    text = format_status(snap, stats, paused=False, estop=False, rejection="M: out of range")
    assert sim_time_of_status(text) == pytest.approx(snap.t)
    for piece in ("RTF 0.98", "overruns 2", "lateness p99 0.35 ms", "**running**", "rejected: M"):
        assert piece in text
    assert "RTF –" in format_status(snap, {"rtf": None}, paused=True, estop=False, rejection=None)
    assert "E-STOP" in format_status(snap, {}, paused=True, estop=True, rejection=None)


def test_y_axes_use_readable_tick_spacings() -> None:
    """A nearly flat force must not print the same tick label several times: the y axes
    may only use 1-2-5 spacings from 1e-3 up."""
    from telesar.viz.plots import Y_INCRS

    assert Y_INCRS[0] == 1e-3 and list(Y_INCRS) == sorted(set(Y_INCRS))
    assert {round(x / 10 ** np.floor(np.log10(x)), 6) for x in Y_INCRS} == {1.0, 2.0, 5.0}


def test_opencv_camera_orientation_is_the_half_turn_about_x() -> None:
    from telesar.viz.head import _MJ_TO_CV, opencv_wxyz

    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        expected = np.empty(4)
        mujoco.mju_mulQuat(expected, q, _MJ_TO_CV)
        np.testing.assert_allclose(opencv_wxyz(q), expected, atol=1e-15)
        np.testing.assert_allclose(opencv_wxyz(q), quat_mul(q, _MJ_TO_CV), atol=1e-15)


def test_chart_tail_is_the_block_mean_of_the_telemetry_and_restarts_on_reset() -> None:
    """The charts' tail (read without the session lock) holds the 50 Hz block means of
    the 1 kHz telemetry of its signals, up to the newest full block; a reset clears it."""
    from telesar.viz.plots import TelemetryTail

    s = Session()
    tail = TelemetryTail(s, seconds=1.0, rate_hz=50.0)
    s.step(75)
    assert tail.pull()
    s.step(130)  # 205 ticks: 10 full blocks of 20, the last 5 wait for the next read
    assert tail.pull()
    w = s.telemetry_window(205)
    for name in ("t", "F_o", "error"):
        means = w[name][:200].reshape(10, 20, -1).mean(axis=1)
        assert np.allclose(tail.column(name), means, rtol=0, atol=1e-12)
    s.reset()
    assert not tail.pull() and len(tail.data) == 0
    s.step(40)
    assert tail.pull() and len(tail.data) == 2
    assert np.allclose(tail.column("t")[:, 0], s.telemetry_window(40)["t"].reshape(2, 20).mean(axis=1))
