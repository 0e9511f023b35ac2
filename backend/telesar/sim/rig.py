"""The two scenarios' hardware: worlds, arm bindings, models, tasks and sensors.

- `telesar`: the operator site (master arm, scene_operator.xml) and the remote site
  (7-DOF slave with wall, table, handshake partner, scene_remote.xml) as two worlds. The
  slave uses the modified scheme: J3 out of the task Jacobian, PD to the operator's theta3.
- `dual_master`: experiments 1-3. One world (scene_dual.xml) with the right master as
  master and the left master as virtual slave. The left arm's task frame is its shoulder
  frame shifted so that both grips coincide at home: "when the right arm is moved to the
  left, the left arm also moves to the left". With `axes="yaw"` every joint but the
  shoulder yaw is locked (experiment 1) and the task is the grip's arc about the yaw axis.

The rig owns the ids of the environment's objects (wall, partner, forearm weight): it
checks an `Environment` and writes it into the remote world.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from telesar.arms.model import ArmModel
from telesar.arms.spec import LEFT_MASTER, MASTER, RIGHT_MASTER, SLAVE, ArmSpec
from telesar.control.base import SideContext
from telesar.control.task import ArcTask, Task, TaskPose, TaskState, WristTask
from telesar.errors import ParameterError, UnknownNameError
from telesar.sim.config import Environment
from telesar.sim.sensors import Encoders, WristFT
from telesar.sim.world import ArmBinding, World

Array = np.ndarray

SCENARIOS = ("telesar", "dual_master")
AXES = ("all", "yaw")

#: Master encoder resolution: 500-count encoders x4 on the motor, times the joint's
#: reduction ratio (Table 4); slave: the same encoders on ratio-50 harmonic drives.
MASTER_RATIOS = np.array([125.0, 625 / 6, 625 / 6, 525 / 4, 525 / 4, 525 / 4])
SLAVE_RATIOS = np.full(7, 50.0)
ENCODER_COUNTS = 2000.0

#: Index of J3 (shoulder roll) in the slave's joint order.
SLAVE_ROLL = 2


@dataclass
class Side:
    """One arm with everything its controller needs."""

    spec: ArmSpec
    binding: ArmBinding
    model: ArmModel
    task: Task
    ctx: SideContext
    encoders: Encoders
    ft: WristFT
    home_q: Array
    wire: Array | None  # constant wire wrench on the arm [N, N m], world axes

    def task_error(self, a: TaskState | TaskPose, b: TaskState | TaskPose) -> Array:
        """The task error a - b (position [m], rotation vector [rad]) in this side's task."""
        return self.task.error(a, TaskPose(b.x, b.R))


@dataclass
class Rig:
    scenario: str
    axes: str
    worlds: list[World]
    master: Side
    slave: Side
    remote: World  # the world with the environment
    weight_body: int
    weight_geom: int
    weight_mass: float
    wall_mocap: int  # mocap index of the wall, -1 if none
    wall_geom: int
    partner_mocap: int
    partner_home: Array | None

    def check_environment(self, env: Environment) -> None:
        """ParameterError naming the option unless `env` fits this rig."""
        for key in ("wall", "forearm_weight", "partner"):
            if not isinstance(getattr(env, key), bool):
                raise ParameterError(key, f"{getattr(env, key)!r} is not a boolean", "true or false")
        if isinstance(env.wall_x, bool) or not isinstance(env.wall_x, (int, float)):
            raise ParameterError("wall_x", f"{env.wall_x!r} is not a number", "0.2 <= wall_x <= 0.9 m")
        if not np.isfinite(env.wall_x) or not 0.2 <= env.wall_x <= 0.9:
            raise ParameterError("wall_x", f"{env.wall_x!r} m", "0.2 <= wall_x <= 0.9 m")
        if env.partner and self.partner_mocap < 0:
            raise ParameterError("partner", "this scenario has no handshake partner", "false")

    def apply_environment(self, env: Environment) -> None:
        """Write `env` into the remote world (and the forearm weight into the slave's
        model, which its controllers use)."""
        m, d = self.remote.model, self.remote.data
        if self.wall_mocap >= 0:
            pos = d.mocap_pos[self.wall_mocap]
            # The wall face is 10 mm in front of its body origin; x is in the slave's task frame.
            offset = self.slave.task.offset[0] if hasattr(self.slave.task, "offset") else 0.0
            base_x = self.slave.binding.world.model.body_pos[0][0]
            pos[0] = (env.wall_x + 0.01 + base_x - offset) if env.wall else 5.0
            m.geom_rgba[self.wall_geom, 3] = 0.6 if env.wall else 0.0
        if self.partner_mocap >= 0 and self.partner_home is not None:
            # Removed = parked 5 m to the side (not below: the floor plane would catch it).
            d.mocap_pos[self.partner_mocap] = (
                self.partner_home if env.partner else self.partner_home + np.array([0.0, -5.0, 0.0])
            )
            pg = m.geom("partner_hand").id
            m.geom_rgba[pg, 3] = 1.0 if env.partner else 0.0
            m.geom_rgba[m.geom("partner_arm").id, 3] = 1.0 if env.partner else 0.0
        if self.weight_body >= 0:
            mass = self.weight_mass if env.forearm_weight else 0.0
            r, h = 0.055, 0.04
            m.body_mass[self.weight_body] = mass
            m.body_inertia[self.weight_body] = [
                mass * (3 * r * r + h * h) / 12,
                mass * (3 * r * r + h * h) / 12,
                0.5 * mass * r * r,
            ]
            m.geom_rgba[self.weight_geom, 3] = 1.0 if env.forearm_weight else 0.0
            # The controllers' model knows the weight (section 4.3, third experiment).
            self.slave.model.set_payload("forearm_weight", mass)


def _joints(model: ArmModel) -> tuple[str, ...]:
    return model.joint_names


def _side(
    world: World,
    spec: ArmSpec,
    model: ArmModel,
    task_fn,
    ctx: SideContext,
    ratios: Array,
    rng: np.random.Generator,
    ft_cutoff_hz: float,
    ft_noise: tuple[float, float],
) -> Side:
    binding = world.bind(spec, _joints(model))
    home_q = binding.q()
    task = task_fn(model, home_q)
    wire = None
    tension = world.custom_numeric("wire_tension", 0.0)
    if spec.wire_site and tension > 0:
        ctx.wire_force = np.array([0.0, 0.0, tension])
        wire = np.array([0.0, 0.0, tension, 0.0, 0.0, 0.0])
        # The controllers take the wire's pull at the wrist point: check it is there.
        m = world.model
        wire_pos = world.data.site_xpos[m.site(spec.prefix + spec.wire_site).id]
        if np.linalg.norm(wire_pos - binding.wrist_pose()[0]) > 1e-9:
            raise ValueError(f"{spec.name}: wire site is not at the wrist point")
    all_joints = ArmModel.all_joint_names(spec)
    enc = Encoders(
        binding, ENCODER_COUNTS, np.array([ratios[all_joints.index(j)] for j in model.joint_names])
    )
    ft = WristFT(binding, rng, cutoff_hz=ft_cutoff_hz, noise_force=ft_noise[0], noise_torque=ft_noise[1])
    return Side(spec, binding, model, task, ctx, enc, ft, home_q, wire)


def build_rig(
    scenario: str,
    axes: str,
    rng: np.random.Generator,
    ft_cutoff_hz: float = 100.0,
    ft_noise: tuple[float, float] = (0.0, 0.0),
) -> Rig:
    """Build the worlds and arms of a scenario."""
    if scenario not in SCENARIOS:
        raise UnknownNameError("scenario", scenario, SCENARIOS)
    if axes not in AXES:
        raise UnknownNameError("axes", axes, AXES)
    if scenario == "telesar":
        if axes != "all":
            raise UnknownNameError("axes for scenario telesar", axes, ["all"])
        op = World("telesar_master", "scene_operator.xml")
        remote = World("telesar_slave", "scene_remote.xml")
        mm, sm = ArmModel(MASTER), ArmModel(SLAVE)
        master = _side(
            op,
            MASTER,
            mm,
            lambda a, q: WristTask(a),
            SideContext(),
            MASTER_RATIOS,
            rng,
            ft_cutoff_hz,
            ft_noise,
        )
        slave = _side(
            remote,
            SLAVE,
            sm,
            lambda a, q: WristTask(a, exclude=(SLAVE_ROLL,)),
            SideContext(pd_joint=SLAVE_ROLL),
            SLAVE_RATIOS,
            rng,
            ft_cutoff_hz,
            ft_noise,
        )
        worlds = [op, remote]
    else:
        locked_r: dict[str, float] = {}
        locked_l: dict[str, float] = {}
        home = World("telesar_master", "scene_dual.xml")
        if axes == "yaw":
            probe_r, probe_l = ArmModel(RIGHT_MASTER), ArmModel(LEFT_MASTER)
            qr = home.bind(RIGHT_MASTER, probe_r.joint_names).q()
            ql = home.bind(LEFT_MASTER, probe_l.joint_names).q()
            locked_r = {n: float(v) for n, v in zip(probe_r.joint_names, qr, strict=True) if n != "JT1_joint"}
            locked_l = {n: float(v) for n, v in zip(probe_l.joint_names, ql, strict=True) if n != "JT1_joint"}
            world = World(
                "telesar_master",
                "scene_dual.xml",
                locked={
                    **{"right_" + k: v for k, v in locked_r.items()},
                    **{"left_" + k: v for k, v in locked_l.items()},
                },
            )
        else:
            world = home
        mm, sm = ArmModel(RIGHT_MASTER, locked_r), ArmModel(LEFT_MASTER, locked_l)
        # Shift the left arm's task frame so both grips coincide at home (translation only:
        # both shoulder frames have the same axes).
        p_r = mm.wrist(home.bind(RIGHT_MASTER, mm.joint_names).q(), np.zeros(mm.nv)).p
        p_l = sm.wrist(home.bind(LEFT_MASTER, sm.joint_names).q(), np.zeros(sm.nv)).p
        offset = p_r - p_l
        if axes == "yaw":

            def arc(sign: float):
                def make(a: ArmModel, q: Array) -> Task:
                    p, _ = a.frame_pose(q, a.spec.wrist_site)
                    axis_p, _ = a.frame_pose(q, "master_link1")
                    r = float(np.linalg.norm((p - axis_p)[:2]))
                    return ArcTask(a, 0, r, sign)

                return make

            # Positive yaw of the right arm moves its grip to +y (left); the mirrored left
            # arm's positive yaw moves its grip to -y, hence the sign.
            mtask, stask = arc(1.0), arc(-1.0)
        else:
            mtask = lambda a, q: WristTask(a)  # noqa: E731
            stask = lambda a, q: WristTask(a, offset=offset)  # noqa: E731
        master = _side(
            world, RIGHT_MASTER, mm, mtask, SideContext(), MASTER_RATIOS, rng, ft_cutoff_hz, ft_noise
        )
        slave = _side(
            world, LEFT_MASTER, sm, stask, SideContext(), MASTER_RATIOS, rng, ft_cutoff_hz, ft_noise
        )
        worlds = [world]
        remote = world
    m = remote.model
    wname = remote.custom_text("forearm_weight_body")
    weight_body = m.body(wname).id if wname else -1
    weight_geom = int(np.flatnonzero(m.geom_bodyid == weight_body)[0]) if weight_body >= 0 else -1
    wall_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "wall")
    partner_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "partner_base")
    return Rig(
        scenario=scenario,
        axes=axes,
        worlds=worlds,
        master=master,
        slave=slave,
        remote=remote,
        weight_body=weight_body,
        weight_geom=weight_geom,
        weight_mass=remote.custom_numeric("forearm_weight_mass", 0.5),
        wall_mocap=int(m.body_mocapid[wall_body]) if wall_body >= 0 else -1,
        wall_geom=m.geom("wall").id if wall_body >= 0 else -1,
        partner_mocap=int(m.body_mocapid[partner_body]) if partner_body >= 0 else -1,
        partner_home=remote.data.mocap_pos[m.body_mocapid[partner_body]].copy()
        if partner_body >= 0
        else None,
    )
