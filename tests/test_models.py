"""The MJCF robot models and scenes under models/ against the paper's tables.

Checks, Menagerie-style: every robot file and scene compiles and runs 1000 steps (>= 1 s)
from `home` without MuJoCo warnings; the joint ranges, torque limits and slave mass are
the paper's (Tables 1, 3, 4, 5; 7.3 kg); every moving body has its own inertial; the left
master file is the current output of mirror.py and the mirror image of the right; the home
keyframes put the master grip at the slave's wrist pose; the robot READMEs list the values
the files actually use.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from telesar.paths import models_dir

MODELS = models_dir()
SLAVE_XML = MODELS / "telesar_slave" / "telesar_slave.xml"
MASTER_XML = MODELS / "telesar_master" / "telesar_master.xml"
LEFT_MASTER_XML = MODELS / "telesar_master" / "telesar_master_left.xml"
REMOTE_XML = MODELS / "telesar_slave" / "scene_remote.xml"
OPERATOR_XML = MODELS / "telesar_master" / "scene_operator.xml"
DUAL_XML = MODELS / "telesar_master" / "scene_dual.xml"
MIRROR_PY = MODELS / "telesar_master" / "mirror.py"

ROBOTS = [SLAVE_XML, MASTER_XML, LEFT_MASTER_XML]
SCENES = [REMOTE_XML, OPERATOR_XML, DUAL_XML]
ALL_FILES = ROBOTS + SCENES

#: Table 1: slave mobility range [deg].
TABLE1 = {
    "J1_joint": (-180, 180),
    "J2_joint": (0, 180),
    "J3_joint": (-180, 180),
    "J4_joint": (0, 135),
    "J5_joint": (-180, 180),
    "J6_joint": (-35, 35),
    "J7_joint": (-35, 35),
}
#: Table 3: slave maximum joint torque [N m].
TABLE3 = {"J1": 91.6, "J2": 91.6, "J3": 38.0, "J4": 38.0, "J5": 5.56, "J6": 5.56, "J7": 5.56}
#: Table 4: master mobility range [deg].
TABLE4 = {
    "JT1_joint": (-75, 60),
    "JT2_joint": (-30, 100),
    "JT3_joint": (-140, 0),
    "JT4_joint": (-180, 180),
    "JT5_joint": (-50, 230),
    "JT6_joint": (-180, 180),
}
#: Table 5: master maximum joint torque [N m].
TABLE5 = {"JT1": 229.0, "JT2": 191.0, "JT3": 44.9, "JT4": 8.97, "JT5": 8.97, "JT6": 8.97}
#: Table 1: weight of the slave arm [kg].
SLAVE_MASS = 7.3
#: Chosen total moving mass of one master arm [kg] (not in the paper; models/README.md).
MASTER_MASS = 6.5

#: y -> -y, the reflection between the right and the left master.
MIRROR = np.diag([1.0, -1.0, 1.0])


def _ids(paths: list[Path]) -> list[str]:
    return [p.name for p in paths]


def _load(path: Path) -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_path(str(path))
    return m, mujoco.MjData(m)


def _at_home(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)


def _random_q(m: mujoco.MjModel, rng: np.random.Generator) -> np.ndarray:
    """Joint angles [rad] uniform in the joint ranges (all joints are limited hinges)."""
    return rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])


def _site_pose(m: mujoco.MjModel, d: mujoco.MjData, q: np.ndarray, site: str):
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    return d.site(site).xpos.copy(), d.site(site).xmat.reshape(3, 3).copy()


# -- compile and step ----------------------------------------------------------------------
@pytest.mark.parametrize("path", ALL_FILES, ids=_ids(ALL_FILES))
def test_compiles_and_steps_one_second_without_warnings(path: Path) -> None:
    """At least 1 s and at least 1000 steps from `home` with zero ctrl (scenes: 1000 steps
    of 1 ms; robot files keep MuJoCo's default 2 ms, so 1000 steps are 2 s): no MuJoCo
    warning of any kind (`data.warning[i].number == 0` for all i), finite state."""
    m, d = _load(path)
    assert m.nkey >= 1
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    d.ctrl[:] = 0.0
    n_steps = max(1000, round(1.0 / m.opt.timestep))
    if path in SCENES:
        assert m.opt.timestep == 0.001
    for _ in range(n_steps):
        mujoco.mj_step(m, d)
    warnings = {
        mujoco.mjtWarning(i).name: d.warning[i].number for i in range(len(d.warning)) if d.warning[i].number
    }
    assert not warnings, warnings
    assert d.time == pytest.approx(n_steps * m.opt.timestep, abs=1e-9)
    assert d.time >= 1.0 - 1e-9
    for name in ("qpos", "qvel", "qacc", "qfrc_actuator", "sensordata", "xpos"):
        assert np.isfinite(getattr(d, name)).all(), name


@pytest.mark.parametrize("path", ALL_FILES, ids=_ids(ALL_FILES))
def test_home_keyframe_is_within_joint_ranges(path: Path) -> None:
    """The `home` qpos [rad] lies inside every hinge's range (exact bounds allowed)."""
    m, _ = _load(path)
    qpos = m.key("home").qpos
    for j in range(m.njnt):
        if not m.jnt_limited[j]:
            continue
        value = qpos[m.jnt_qposadr[j]]
        lo, hi = m.jnt_range[j]
        assert lo <= value <= hi, (m.joint(j).name, value, lo, hi)


@pytest.mark.parametrize("path", SCENES, ids=_ids(SCENES))
def test_scene_custom_names_exist(path: Path) -> None:
    """Every custom `<text name="*_site">` / `<text name="*_body">` of a scene names a site
    / body of the compiled scene (the simulation applies the wire or the weight there)."""
    spec = mujoco.MjSpec.from_file(str(path))
    m = spec.compile()
    known = {
        "_site": {m.site(i).name for i in range(m.nsite)},
        "_body": {m.body(i).name for i in range(m.nbody)},
    }
    for text in spec.texts:
        for suffix, names in known.items():
            if text.name.endswith(suffix):
                assert text.data in names, (text.name, text.data)


# -- the paper's numbers -------------------------------------------------------------------
def _check_ranges(m: mujoco.MjModel, table: dict[str, tuple[int, int]], prefix: str) -> None:
    """Hinges `prefix + name` have the table's range [deg] (1e-9 deg)."""
    for name, (lo, hi) in table.items():
        j = m.joint(prefix + name).id
        assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        assert m.jnt_limited[j]
        np.testing.assert_allclose(np.degrees(m.jnt_range[j]), [lo, hi], rtol=0, atol=1e-9)


def _check_torques(m: mujoco.MjModel, table: dict[str, float], prefix: str) -> None:
    """Motors `prefix + name` drive `prefix + name_joint` with unit gear and
    ctrlrange = forcerange = +-table [N m] (1e-12 N m), both limits enabled."""
    for name, tau in table.items():
        a = m.actuator(prefix + name)
        assert m.actuator_trntype[a.id] == mujoco.mjtTrn.mjTRN_JOINT
        assert m.joint(m.actuator_trnid[a.id, 0]).name == f"{prefix}{name}_joint"
        np.testing.assert_array_equal(a.gear, [1, 0, 0, 0, 0, 0])
        assert m.actuator_ctrllimited[a.id] and m.actuator_forcelimited[a.id]
        np.testing.assert_allclose(a.ctrlrange, [-tau, tau], rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.forcerange, [-tau, tau], rtol=0, atol=1e-12)


@pytest.mark.parametrize("path", [SLAVE_XML, REMOTE_XML], ids=_ids([SLAVE_XML, REMOTE_XML]))
def test_slave_moving_mass_is_7_3_kg(path: Path) -> None:
    """Table 1: the arm weighs 7.3 kg; everything moving hangs below slave_link1 (1e-12 kg)."""
    m, _ = _load(path)
    assert m.body_subtreemass[m.body("slave_link1").id] == pytest.approx(SLAVE_MASS, abs=1e-12)
    # The base (mount) carries no mass, so the robot's total is the same 7.3 kg.
    assert m.body_subtreemass[m.body("slave_base").id] == pytest.approx(SLAVE_MASS, abs=1e-12)


@pytest.mark.parametrize("path", [SLAVE_XML, REMOTE_XML], ids=_ids([SLAVE_XML, REMOTE_XML]))
def test_slave_joint_ranges_are_table_1(path: Path) -> None:
    """Table 1 mobility ranges [deg]: seven limited hinges."""
    m, _ = _load(path)
    assert sum(m.joint(j).name.startswith("J") for j in range(m.njnt)) == len(TABLE1)
    _check_ranges(m, TABLE1, "")


@pytest.mark.parametrize("path", [SLAVE_XML, REMOTE_XML], ids=_ids([SLAVE_XML, REMOTE_XML]))
def test_slave_torque_limits_are_table_3(path: Path) -> None:
    """Table 3 joint torques [N m], one torque motor per joint and no other arm actuator
    (the remote scene adds the head's two motors, models/telesar_head)."""
    m, _ = _load(path)
    head = sum(m.actuator(a).name.startswith("head_") for a in range(m.nu))
    assert head == (2 if path == REMOTE_XML else 0)
    assert m.nu - head == len(TABLE3)
    _check_torques(m, TABLE3, "")


#: (file, name prefix, number of master arms in the file)
MASTER_VARIANTS = [
    (MASTER_XML, "", 1),
    (LEFT_MASTER_XML, "", 1),
    (OPERATOR_XML, "", 1),
    (DUAL_XML, "right_", 2),
    (DUAL_XML, "left_", 2),
]
MASTER_IDS = ["right", "left", "operator_scene", "dual_right", "dual_left"]


@pytest.mark.parametrize(("path", "prefix", "arms"), MASTER_VARIANTS, ids=MASTER_IDS)
def test_master_joint_ranges_are_table_4(path: Path, prefix: str, arms: int) -> None:
    """Table 4 mobility ranges [deg] for both masters, standalone and in the scenes."""
    m, _ = _load(path)
    assert m.njnt == arms * len(TABLE4)
    _check_ranges(m, TABLE4, prefix)


@pytest.mark.parametrize(("path", "prefix", "arms"), MASTER_VARIANTS, ids=MASTER_IDS)
def test_master_torque_limits_are_table_5(path: Path, prefix: str, arms: int) -> None:
    """Table 5 joint torques [N m], one torque motor per joint and no other actuator."""
    m, _ = _load(path)
    assert m.nu == arms * len(TABLE5)
    _check_torques(m, TABLE5, prefix)


@pytest.mark.parametrize("path", [MASTER_XML, LEFT_MASTER_XML], ids=["right", "left"])
def test_master_moving_mass_matches_models_readme(path: Path) -> None:
    """The master's mass is not in the paper; the chosen 6.5 kg is what the README states."""
    m, _ = _load(path)
    assert m.body_subtreemass[m.body("master_link1").id] == pytest.approx(MASTER_MASS, abs=1e-12)


# -- inertials -----------------------------------------------------------------------------
@pytest.mark.parametrize("path", ALL_FILES, ids=_ids(ALL_FILES))
def test_every_moving_body_has_an_explicit_inertial(path: Path) -> None:
    """Each body that moves (weld id != world, not mocap) has its own `<inertial>`; each body
    with a joint has mass > 0 and positive principal inertia (a massless body welded to a
    link, like the forearm-weight placeholder, is allowed); compiling with
    `inertiafromgeom="false"` changes no moving body's mass, centre of mass or inertia, so
    no geom contributes inertia. Fixed bodies (the arms' bases, the table) and mocap bodies
    (wall, partner base: moved kinematically) are not checked."""
    spec = mujoco.MjSpec.from_file(str(path))
    m = spec.compile()
    moving = [b for b in range(1, m.nbody) if m.body_weldid[b] != 0 and m.body_mocapid[b] < 0]
    jointed = [b for b in moving if m.body_jntnum[b] > 0]
    assert jointed
    for b in moving:
        assert spec.body(m.body(b).name).explicitinertial, m.body(b).name
    for b in jointed:
        assert m.body_mass[b] > 0.0, m.body(b).name
        assert (m.body_inertia[b] > 0.0).all(), m.body(b).name
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    m_no_geom = spec.compile()
    for field in ("body_mass", "body_ipos", "body_iquat", "body_inertia"):
        np.testing.assert_array_equal(
            getattr(m_no_geom, field)[moving], getattr(m, field)[moving], err_msg=field
        )


# -- the left master -----------------------------------------------------------------------
def _mirror_module():
    spec = importlib.util.spec_from_file_location("telesar_models_mirror", MIRROR_PY)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_left_master_file_is_current_mirror_output() -> None:
    """telesar_master_left.xml is byte for byte what mirror.py's mirrored_xml() returns
    (rerun `python models/telesar_master/mirror.py` after editing telesar_master.xml)."""
    expected = _mirror_module().mirrored_xml()
    assert LEFT_MASTER_XML.read_text() == expected


def test_left_master_is_mirror_image_of_right() -> None:
    """For 50 random in-range q (seed 4), equal joint angles give mirror-image poses:
    p_left = S p_right, R_left = S R_right S with S = diag(1, -1, 1), for every site
    (1e-12 m, 1e-12); the joint-space inertia M(q) [kg m^2] and bias forces [N m] are
    equal (1e-12), which holds only if the inertials are mirrored too."""
    mr, dr = _load(MASTER_XML)
    ml, dl = _load(LEFT_MASTER_XML)
    assert mr.nsite == ml.nsite and mr.nsite > 0
    rng = np.random.default_rng(4)
    Mr = np.zeros((mr.nv, mr.nv))
    Ml = np.zeros((ml.nv, ml.nv))
    for _ in range(50):
        q = _random_q(mr, rng)
        qd = rng.normal(size=mr.nv)
        dr.qpos[:], dl.qpos[:] = q, q
        dr.qvel[:], dl.qvel[:] = qd, qd
        mujoco.mj_forward(mr, dr)
        mujoco.mj_forward(ml, dl)
        for s in range(mr.nsite):
            name = mr.site(s).name
            np.testing.assert_allclose(dl.site(name).xpos, MIRROR @ dr.site(name).xpos, rtol=0, atol=1e-12)
            np.testing.assert_allclose(
                dl.site(name).xmat.reshape(3, 3),
                MIRROR @ dr.site(name).xmat.reshape(3, 3) @ MIRROR,
                rtol=0,
                atol=1e-12,
            )
        mujoco.mj_fullM(mr, dr, Mr)
        mujoco.mj_fullM(ml, dl, Ml)
        np.testing.assert_allclose(Ml, Mr, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dl.qfrc_bias, dr.qfrc_bias, rtol=0, atol=1e-12)


def test_dual_scene_places_the_two_robot_files() -> None:
    """In scene_dual.xml the right arm is telesar_master.xml at the origin and the left arm
    is telesar_master_left.xml shifted by the scene's `left_shoulder_y` (0.38 m) along y:
    wrist site positions and rotations agree for 20 random q (seed 5), 1e-12."""
    md, dd = _load(DUAL_XML)
    mr, dr = _load(MASTER_XML)
    ml, dl = _load(LEFT_MASTER_XML)
    shift = np.array([0.0, md.numeric("left_shoulder_y").data[0], 0.0])
    assert shift[1] == pytest.approx(0.38)
    rng = np.random.default_rng(5)
    for _ in range(20):
        q_right, q_left = _random_q(mr, rng), _random_q(ml, rng)
        dd.qpos[: mr.nq], dd.qpos[mr.nq :] = q_right, q_left
        mujoco.mj_kinematics(md, dd)
        p, R = _site_pose(mr, dr, q_right, "master_wrist")
        np.testing.assert_allclose(dd.site("right_master_wrist").xpos, p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dd.site("right_master_wrist").xmat.reshape(3, 3), R, rtol=0, atol=1e-12)
        p, R = _site_pose(ml, dl, q_left, "master_wrist")
        np.testing.assert_allclose(dd.site("left_master_wrist").xpos, p + shift, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dd.site("left_master_wrist").xmat.reshape(3, 3), R, rtol=0, atol=1e-12)


# -- home poses ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("slave_path", "master_path"),
    [(SLAVE_XML, MASTER_XML), (REMOTE_XML, OPERATOR_XML)],
    ids=["robots", "scenes"],
)
def test_home_puts_master_grip_at_slave_wrist(slave_path: Path, master_path: Path) -> None:
    """At `home` the site master_wrist (grip) and the site slave_wrist have the same
    position in their shoulder frames and both have identity rotation. Tolerance 1e-7 m
    and 1e-7 (rotation-matrix entries): the XML gives lengths and quaternions to 8 digits."""
    ms, ds = _load(slave_path)
    mm, dm = _load(master_path)
    _at_home(ms, ds)
    _at_home(mm, dm)
    p_slave = ds.site("slave_wrist").xpos
    p_master = dm.site("master_wrist").xpos
    np.testing.assert_allclose(p_master, p_slave, rtol=0, atol=1e-7)
    np.testing.assert_allclose(ds.site("slave_wrist").xmat.reshape(3, 3), np.eye(3), atol=1e-7)
    np.testing.assert_allclose(dm.site("master_wrist").xmat.reshape(3, 3), np.eye(3), atol=1e-7)
    # The wrist is in front of and below the shoulder (forearm forward), not at the origin.
    assert p_slave[0] > 0.2 and p_slave[2] < -0.2


# -- the READMEs document the chosen values ------------------------------------------------
_MASS_ROW = re.compile(r"^\| `(\w+)` \| ([\d.]+) \| \(([^)]*)\) \| ([^|]*) \|", re.M)
_JOINT_CLASS_ROW = re.compile(r"^\| `(\w+)` \| (J[^|]*) \|.*\| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|$", re.M)


@pytest.mark.parametrize("path", [SLAVE_XML, MASTER_XML], ids=["slave", "master"])
def test_readme_tables_match_the_robot_file(path: Path) -> None:
    """The robot README's mass table lists every moving body with the MJCF's mass [kg],
    centre of mass [m] and diagonal inertia [kg m^2], and its joint-class table the MJCF's
    armature [kg m^2], damping [N m s/rad] and frictionloss [N m] for every joint it lists
    (all joints listed), so a changed value cannot go undocumented."""
    text = (path.parent / "README.md").read_text()
    spec = mujoco.MjSpec.from_file(str(path))
    m = spec.compile()
    rows = {name: row for name, *row in _MASS_ROW.findall(text)}
    moving = {m.body(b).name for b in range(1, m.nbody) if m.body_weldid[b] != 0}
    assert moving <= set(rows), sorted(moving - set(rows))
    for name, (mass, com, inertia) in rows.items():
        body = spec.body(name)
        assert body is not None, name
        values = inertia.split()
        diag = [float(values[0])] * 3 if "(x3)" in inertia else [float(v) for v in inertia.split(",")]
        np.testing.assert_allclose(body.mass, float(mass), rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(body.ipos, [float(v) for v in com.split(",")], err_msg=name)
        np.testing.assert_allclose(body.inertia, diag, rtol=1e-12, err_msg=name)
    classes = _JOINT_CLASS_ROW.findall(text)
    listed = set()
    for cls, joints, armature, damping, frictionloss in classes:
        for joint_name in (j.strip() + "_joint" for j in joints.split(",")):
            listed.add(joint_name)
            joint = m.joint(joint_name).id
            np.testing.assert_allclose(
                [m.dof_armature[joint], m.dof_damping[joint], m.dof_frictionloss[joint]],
                [float(armature), float(damping), float(frictionloss)],
                rtol=1e-12,
                err_msg=f"{cls} {joint_name}",
            )
    assert listed == {m.joint(j).name for j in range(m.njnt)}
