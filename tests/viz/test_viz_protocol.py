"""The 3D console over viser's wire protocol, driven from Python as a browser would.

Each test opens a real viewer (ViewerHub -> viser server on 127.0.0.1) for a session that
the test steps itself, connects protocol clients (`viser_wire.ViserClient`, in tests/support), and
checks both directions of the one shared state: what a client does reaches the session
(what REST reads: session.law / session.params / session.env / the operator goal), and what
is done to the session (as REST does, through Session.set_*) reaches every client.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import pytest
from viser_wire import ViserClient

from telesar.kinematics import swivel as swivel_ik
from telesar.sim.inputs import REACH
from telesar.viz.overlays import FORCE_SCALE
from telesar.viz.scene import site_pose

if TYPE_CHECKING:
    from conftest import Twin

TARGET = "/operator/hand_target"


def vec(c: ViserClient, label: str) -> list[float] | None:
    v = c.gui_value(label)
    return None if v is None else [float(x) for x in np.atleast_1d(v)]


def node_pose(c: ViserClient, name: str) -> tuple[np.ndarray, np.ndarray]:
    n = c.nodes[name]
    return np.asarray(n.position, float), np.asarray(n.wxyz, float)


def poses_match(c: ViserClient, name: str, p: np.ndarray, q: np.ndarray, tol: float = 1e-6) -> bool:
    if name not in c.nodes:
        return False
    cp, cq = node_pose(c, name)
    return bool(np.allclose(cp, p, atol=tol) and np.allclose(cq, q, atol=tol))


def test_scene_has_both_arms_from_their_mjcf_and_the_gizmo(twin: Twin) -> None:
    c = twin.client()
    session = twin.session
    roots = {"telesar_master/scene_operator.xml": "/operator", "telesar_slave/scene_remote.xml": "/remote"}
    for world in session.rig.worlds:
        m, root = world.model, roots[world.scene]
        for b in range(1, m.nbody):
            body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            assert c.nodes[f"{root}/{body}"].type == "FrameMessage"
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            parent = root if body == 0 else f"{root}/{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)}"
            node = c.nodes[f"{parent}/{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)}"]
            plane = m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE
            assert node.type == ("GridMessage" if plane else "MeshMessage")
            assert node.visible == (m.geom_rgba[g, 3] > 0)  # hidden: the weight and the partner
    assert c.nodes[TARGET].type == "TransformControlsMessage"
    # The remote site stands beside the operator site, both labelled.
    assert np.allclose(c.nodes["/remote"].position, twin.viewer.options.remote_offset)
    assert c.nodes["/operator/label"].type == c.nodes["/remote/label"].type == "LabelMessage"

    # One frame per body follows the simulated poses (bodies with nothing shown wait).
    twin.session.step(200)
    snap = twin.session.snapshot()
    for key, root in roots.items():
        xpos, xquat = snap.bodies[key]
        m = next(w.model for w in session.rig.worlds if w.scene == key)
        for b in range(1, m.nbody):
            if not np.any(m.geom_rgba[m.geom_bodyid == b, 3] > 0):
                continue
            name = f"{root}/{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)}"
            p, q = xpos[b], xquat[b]
            c.wait_for(lambda c, n=name, p=p, q=q: poses_match(c, n, p, q, 1e-6), timeout=3)


def test_gizmo_drag_moves_the_operator_target(twin: Twin) -> None:
    c, other = twin.client(), twin.client()
    snap = twin.session.snapshot()
    goal = snap.target_position + np.array([0.03, 0.05, -0.02])
    wxyz = np.array([math.cos(0.1), 0.0, 0.0, math.sin(0.1)])
    c.drag_gizmo(TARGET, goal, wxyz)
    data = twin.events.wait("operator")
    np.testing.assert_allclose(data["position"], goal)
    twin.session.step(1)
    np.testing.assert_allclose(twin.session.operator.goal_p, goal)
    twin.session.step(400)  # the goal is smoothed in: the target and the master follow
    after = twin.session.snapshot()
    assert np.linalg.norm(after.target_position - goal) < 0.2 * np.linalg.norm(snap.target_position - goal)
    assert np.linalg.norm(after.master.position - goal) < np.linalg.norm(snap.master.position - goal)
    # Another viewer of the session sees the gizmo where the first one put it.
    other.wait_for(lambda o: np.allclose(o.nodes[TARGET].position, goal, atol=1e-9))


def test_swivel_slider_sets_the_operator_swivel(twin: Twin) -> None:
    c = twin.client()
    c.set_gui("elbow swivel [deg]", -30.0)
    data = twin.events.wait("operator")
    assert data["swivel"] == pytest.approx(math.radians(-30.0))
    twin.session.step(1)
    assert twin.session.operator.goal_swivel == pytest.approx(math.radians(-30.0))


def test_gui_change_reaches_the_session(twin: Twin) -> None:
    c = twin.client()
    c.set_gui("M translation [kg]", (8.0, 9.0, 10.0))
    twin.events.wait("control")
    twin.session.step(2)
    assert twin.session.params["M"].tolist() == [8.0, 9.0, 10.0, 0.06, 0.06, 0.06]

    c.set_gui("Kd3 [N m s/rad]", 12.5)
    twin.events.wait("control", 2)
    twin.session.step(2)
    assert twin.session.params["Kd3"].tolist() == [12.5]
    assert twin.session.params["M"].tolist()[:3] == [8.0, 9.0, 10.0]

    c.set_gui("law", "symmetric")
    twin.events.wait("control", 3)
    twin.session.step(2)
    assert twin.session.law.name == "symmetric"
    # The inputs are rebuilt from the new law's ParamSpecs.
    c.wait_for(
        lambda c: c.gui_by_label("Kp translation [N/m]") and c.gui_by_label("M translation [kg]") is None
    )


def test_session_change_reaches_every_viewer(twin: Twin) -> None:
    a, b = twin.client(), twin.client()
    twin.session.set_control(params={"K": [30.0, 31.0, 32.0, 0.3, 0.3, 0.3]})  # as REST does
    for c in (a, b):
        c.wait_for(lambda c: vec(c, "K translation [N/m]") == [30.0, 31.0, 32.0])
        c.wait_for(lambda c: vec(c, "K rotation [N m/rad]") == [0.3, 0.3, 0.3])
    twin.session.step(5)  # applied: the snapshot agrees, nothing reverts
    # Pushing the value to the GUI fired its callbacks with client=None: no echo back.
    n = twin.viewer.frames
    while twin.viewer.frames < n + 3:  # a few more frames (the viewer runs at its fps)
        time.sleep(0.01)
    assert [e for e, _ in twin.events.seen].count("control") == 1
    twin.session.set_control(law="force_feedback")
    for c in (a, b):
        c.wait_for(lambda c: c.gui_value("law") == "force_feedback" and vec(c, "Kf [1]") == [2.0])
    assert vec(a, "K translation [N/m]") is None
    # A change in one viewer shows in the other.
    a.set_gui("Kf [1]", 3.5)
    b.wait_for(lambda c: vec(c, "Kf [1]") == [3.5])
    twin.events.wait("control", 3)
    twin.session.step(2)
    assert twin.session.params["Kf"].tolist() == [3.5]


def test_environment_toggles_both_ways_and_geoms_follow_alpha(twin: Twin) -> None:
    c = twin.client()
    wall = "/remote/wall/wall"
    assert c.nodes[wall].visible
    c.set_gui("wall", False)
    twin.events.wait("environment")
    twin.session.step(2)
    assert twin.session.env.wall is False
    c.wait_for(lambda c: not c.nodes[wall].visible)

    twin.session.set_environment(wall=True, wall_x=0.6, forearm_weight=True)  # as REST does
    c.wait_for(lambda c: c.gui_value("wall") is True and c.gui_value("wall face x [m]") == pytest.approx(0.6))
    c.wait_for(lambda c: c.gui_value("0.5 kg forearm weight") is True)
    twin.session.step(2)
    snap = twin.session.snapshot()
    m = twin.session.rig.remote.model
    wall_body = m.body("wall").id
    xpos = snap.bodies[twin.session.rig.remote.scene][0]
    c.wait_for(
        lambda c: c.nodes[wall].visible and np.allclose(c.nodes["/remote/wall"].position, xpos[wall_body])
    )
    c.wait_for(lambda c: c.nodes["/remote/forearm_weight/forearm_weight"].visible)
    weight = m.body("forearm_weight").id  # shown now: its frame follows the forearm
    xpos, xquat = snap.bodies[twin.session.rig.remote.scene]
    c.wait_for(lambda c: poses_match(c, "/remote/forearm_weight", xpos[weight], xquat[weight]))

    c.set_gui("handshake partner", True)
    twin.events.wait("environment", 3)
    twin.session.step(2)
    assert twin.session.env.partner is True
    c.wait_for(lambda c: c.nodes["/remote/partner_hand/partner_hand"].visible)
    twin.session.set_environment(partner=False)
    twin.session.step(2)
    c.wait_for(
        lambda c: (
            not c.nodes["/remote/partner_hand/partner_hand"].visible
            and c.gui_value("handshake partner") is False
        )
    )


def test_rejected_inputs_are_shown_and_reverted(twin: Twin) -> None:
    c = twin.client()
    c.set_gui("M translation [kg]", (-1.0, 6.0, 6.0))  # below the 0.1 kg minimum
    c.wait_for(lambda c: any("M" in n.get("title", "") for n in c.notifications))
    c.wait_for(lambda c: vec(c, "M translation [kg]") == [6.0, 6.0, 6.0])
    status = next(
        g for g in c.gui.values() if g.type == "GuiMarkdownMessage" and "t = " in g.props["_markdown"]
    )
    c.wait_for(lambda c: "rejected: M" in status.props["_markdown"])
    twin.session.step(2)
    assert twin.session.params["M"].tolist()[:3] == [6.0, 6.0, 6.0]
    assert [e for e, _ in twin.events.seen].count("control") == 0

    # Beyond the operator's reach the gizmo is clamped onto the reachable sphere, not
    # refused: no notification, and the gizmo comes back onto the sphere.
    c.drag_gizmo(TARGET, (1.5, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))  # |p| > 1 m
    c.wait_for(lambda c: np.allclose(c.nodes[TARGET].position, (REACH, 0.0, 0.0), atol=1e-6))
    twin.session.step(1)
    np.testing.assert_allclose(twin.session.operator.goal_p, (REACH, 0.0, 0.0), atol=1e-6)
    assert not any("hand target" in n.get("title", "") for n in c.notifications)


def test_buttons_pause_resume_reset_and_estop(twin: Twin) -> None:
    c = twin.client()
    ctl = twin.controls
    c.click("Pause")
    c.wait_for(lambda c: c.gui_by_label("Resume"))
    assert ctl.paused and ctl.calls == ["pause"]
    c.click("Resume")
    c.wait_for(lambda c: c.gui_by_label("Pause"))
    assert not ctl.paused

    twin.session.step(300)
    c.click("Reset")
    twin.events.wait("reset")
    assert twin.session.tick == 0

    c.click("E-stop")
    c.wait_for(lambda c: twin.session.status == "estopped")
    twin.session.step(1)
    c.wait_for(lambda c: c.gui_by_label("E-stop (latched)"))
    status = next(
        g for g in c.gui.values() if g.type == "GuiMarkdownMessage" and "t = " in g.props["_markdown"]
    )
    c.wait_for(lambda c: "E-STOP" in status.props["_markdown"])
    c.click("Reset")
    c.wait_for(lambda c: twin.session.status != "estopped")


def test_reset_over_rest_puts_the_gizmo_home(twin: Twin) -> None:
    c = twin.client()
    home = twin.session.snapshot().target_position
    c.drag_gizmo(TARGET, home + np.array([0.0, 0.06, 0.0]), (1.0, 0.0, 0.0, 0.0))
    twin.events.wait("operator")
    twin.session.step(100)
    twin.session.reset()
    c.wait_for(lambda c: np.allclose(c.nodes[TARGET].position, home, atol=1e-9))


def test_ghost_arrows_and_plots_follow_the_twin(twin: Twin) -> None:
    c = twin.client()
    home = twin.session.snapshot().target_position
    c.drag_gizmo(TARGET, home + np.array([0.0, 0.08, 0.0]), (1.0, 0.0, 0.0, 0.0))
    twin.events.wait("operator")
    twin.session.step(300)
    snap = twin.session.snapshot()
    assert snap.operator_q is not None
    P, _, _ = swivel_ik.forward(snap.operator_q)
    c.wait_for(
        lambda c: (
            c.nodes["/operator/ghost/hand"].visible
            and np.allclose(c.nodes["/operator/ghost/hand"].position, P, atol=1e-9)
        )
    )

    # F_o at the master's grip, FORCE_SCALE m per N.
    assert np.linalg.norm(snap.F_o[:3]) > 0.3
    op = twin.session.rig.master.binding.world
    grip, _ = site_pose(op.model, twin.session.rig.master.binding.wrist_site, *snap.bodies[op.scene])

    def arrow_ok(c: ViserClient) -> bool:
        n = c.nodes["/operator/F_o"]
        pts = np.asarray(n.props["points"], float).reshape(-1, 2, 3)
        return (
            n.visible
            and np.allclose(pts[0, 0], grip, atol=1e-5)
            and np.allclose(pts[0, 1] - pts[0, 0], FORCE_SCALE * snap.F_o[:3], atol=1e-5)
        )

    c.wait_for(arrow_ok)

    # uPlot charts get the telemetry window, F_o vs F_e, up to the latest tick.
    def plotted(c: ViserClient) -> bool:
        charts = [g for g in c.gui.values() if g.type == "GuiUplotMessage"]
        return (
            len(charts) == 5
            and all(len(g.props["data"][0]) > 2 for g in charts)
            and (abs(float(charts[0].props["data"][0][-1]) - snap.t) < 0.03)
        )

    c.wait_for(plotted)


def test_dual_master_has_one_world(make_twin: Callable[[str], Twin]) -> None:
    twin = make_twin("dual_master")
    c = twin.client()
    assert "/dual/right_master_grip" in c.nodes and "/dual/left_master_grip" in c.nodes
    assert not any(n.startswith(("/operator", "/remote")) for n in c.nodes)
    assert not any("ghost" in n for n in c.nodes)
    assert c.gui_by_label("elbow swivel [deg]")[1].props["disabled"]
    home = twin.session.snapshot().target_position
    c.drag_gizmo("/dual/hand_target", home + np.array([0.0, 0.03, 0.0]), (1.0, 0.0, 0.0, 0.0))
    twin.events.wait("operator")
    twin.session.step(1)
    np.testing.assert_allclose(twin.session.operator.goal_p, home + np.array([0.0, 0.03, 0.0]))


def test_hub_ports_and_lifecycle(twin: Twin) -> None:
    hub = twin.hub
    assert hub.port_of("test") == twin.port
    assert hub.open("test", twin.session, twin.controls) == twin.port
    with pytest.raises(ValueError):
        hub.open("test", object(), twin.controls)  # type: ignore[arg-type]
    assert hub.port_of("nope") is None
    hub.close("test")
    assert hub.port_of("test") is None
    assert twin.viewer._on_session_event not in twin.session.listeners
    with pytest.raises(OSError):
        ViserClient.to_port(twin.port)


def test_viewer_watches_while_another_client_holds_the_lock(twin: Twin) -> None:
    """One driver per session: with the control lock held elsewhere (the API attaches the
    holder as the session's driver), the viewer's gizmo and GUI inputs are refused."""
    c = twin.client()
    home = np.asarray(c.nodes[TARGET].position, float)
    twin.session.attach_driver("script-1")
    # One notification per drag, however many updates it sends.
    c.drag_gizmo(TARGET, home + np.array([0.0, 0.05, 0.0]), (1.0, 0.0, 0.0, 0.0), end=False)
    for dy in (0.06, 0.07, 0.08):
        c.drag_gizmo(TARGET, home + np.array([0.0, dy, 0.0]), (1.0, 0.0, 0.0, 0.0), start=False, end=False)
    c.drag_gizmo(TARGET, home + np.array([0.0, 0.09, 0.0]), (1.0, 0.0, 0.0, 0.0), start=False)
    c.wait_for(lambda c: any("hand target" in n.get("title", "") for n in c.notifications))
    c.wait_for(lambda c: np.allclose(c.nodes[TARGET].position, home))
    assert sum("hand target" in n.get("title", "") for n in c.notifications) == 1
    c.set_gui("law", "symmetric")
    c.wait_for(lambda c: any("control law" in n.get("title", "") for n in c.notifications))
    twin.session.step(2)
    assert twin.session.law.name == "impedance"
    np.testing.assert_allclose(twin.session.snapshot().goal_position, home, atol=1e-9)
    twin.session.detach_driver()
    c.drag_gizmo(TARGET, home + np.array([0.0, 0.05, 0.0]), (1.0, 0.0, 0.0, 0.0))
    twin.events.wait("operator")


def test_head_frusta_eye_images_and_the_eye_view(twin: Twin) -> None:
    """Issue 9: the head's two frusta sit on the eyes (viser's OpenCV camera frame: MuJoCo's
    turned 180 deg about x), the eye images appear on them when asked, and "look through the
    robot's eyes" puts the client's camera at the left eye."""
    from telesar.viz.head import opencv_wxyz

    c = ViserClient.to_port(twin.port, keep_frames=True)
    twin.clients.append(c)
    c.wait_for(lambda c: "/remote/eye_left" in c.nodes and c.gui_by_label("look through the robot's eyes"))
    twin.session.set_head(yaw=-0.4, pitch=0.6)
    twin.session.step(1200)
    head = twin.session.snapshot().head
    assert head is not None
    for eye, pose in (("left", head.left), ("right", head.right)):
        c.wait_for(
            lambda c, e=eye, p=pose: poses_match(c, f"/remote/eye_{e}", p.position, opencv_wxyz(p.wxyz), 1e-6)
        )
    # OpenCV +z (the frustum's axis) is the MuJoCo camera's -z: the looking direction.
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, opencv_wxyz(head.left.wxyz))
    look = np.array([math.cos(0.6) * math.cos(-0.4), math.cos(0.6) * math.sin(-0.4), -math.sin(0.6)])
    np.testing.assert_allclose(R.reshape(3, 3)[:, 2], look, atol=1e-6)

    c.set_gui("eye images on the frusta", True)
    c.wait_for(lambda c: c.nodes["/remote/eye_left"].props.get("_image_data") is not None, timeout=60)

    c.set_gui("look through the robot's eyes", True)
    offset = np.asarray(twin.viewer.options.remote_offset)

    def camera_at_eye(c: ViserClient) -> bool:
        for f in c.frames[::-1]:
            for m in f.messages:
                if m.get("type") == "SetCameraPositionMessage":
                    return bool(np.allclose(m["position"], head.left.position + offset, atol=1e-6))
        return False

    c.wait_for(camera_at_eye, timeout=10)
