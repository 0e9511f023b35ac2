"""ctypes mirrors of the C structs of csrc/ts_engine.h (same fields, same order).

Only double, int64 and pointer fields are used, so the two layouts agree without padding
rules; `check()` compares the sizes and a few offsets with the compiled library's.
"""

from __future__ import annotations

import ctypes

D, I, P = ctypes.c_double, ctypes.c_int64, ctypes.c_void_p  # noqa: E741
NV = 8  # TS_NV
NQ = 48  # TS_NQ
FRAME = 40  # TS_FRAME
NET_RING = 4096  # TS_NET_RING: the network model's ring of frames per direction (network.RING)
SCRIPT = 20  # TS_SCRIPT: a scripted operator target p[3], R[9] (row-major), v[3], w[3], swivel, rate
#: Offsets in a channel frame (ts_tick.c F_*): pose x [m] (3, or 1 for the arc task),
#: R (9, row-major), xd (dim), force (dim), theta3 [rad], theta3d [rad/s], and two flags;
#: the passivity tools' sender energy [J] and wave variable (dim), each with its flag.
F_X, F_R, F_XD, F_FORCE, F_TH3, F_TH3D, F_HAS_TH3, F_HAS_R = 0, 3, 12, 18, 24, 25, 26, 27
F_ENERGY, F_HAS_ENERGY, F_WAVE, F_HAS_WAVE = 28, 29, 30, 36

LAW_IDS = {"impedance": 0, "symmetric": 1, "force_feedback": 2}
TRIP_NONE, TRIP_TORQUE, TRIP_NONFINITE, TRIP_SPEED, TRIP_PINNED, TRIP_ENERGY, TRIP_HEAD = range(7)


class Arm(ctypes.Structure):
    _fields_ = [
        ("m", P),
        ("d", P),
        ("nv", I),
        ("nvm", I),
        ("dof", I * NV),
        ("site", I),
        ("site_body", I),
        ("payload_body", I),
        ("payload_mass", D),
        ("payload_inertia", D * 3),
        ("damping", D * NV),
        ("frictionloss", D * NV),
        ("tau_max", D * NV),
        ("task_kind", I),
        ("dim", I),
        ("nact", I),
        ("all_active", I),
        ("has_offset", I),
        ("active", I * NV),
        ("offset", D * 3),
        ("arc_joint", I),
        ("arc_gain", D),
        ("has_wire", I),
        ("pd_joint", I),
        ("wire_force", D * 3),
        ("pm", P),
        ("pd", P),
        ("qpos_adr", I * NV),
        ("dof_adr", I * NV),
        ("act_id", I * NV),
        ("ft_force_adr", I),
        ("ft_torque_adr", I),
        ("ft_site", I),
        ("wrist_site", I),
        ("ft_body", I),
        ("wire_body", I),
        ("calib_mass", D),
        ("calib_com", D * 3),
        ("gravity", D * 3),
        ("wire_wrench", D * 6),
        ("enc_res", D * NV),
        ("ft_alpha", D),
        ("ft_y", D * 6),
        ("ft_last_true", D * 6),
        ("ft_noise", D * 6),
        ("ft_primed", I),
        ("ft_noisy", I),
        ("s_lo", D * NV),
        ("s_hi", D * NV),
        ("s_vmax", D * NV),
        ("s_k", D * NV),
        ("s_d", D * NV),
        ("s_dv", D * NV),
        ("pinned", I * NV),
        ("saturated", I),
        ("s_tick", I),
        ("q", D * NV),
        ("qd", D * NV),
        ("x", D * 3),
        ("R", D * 9),
        ("xd", D * 6),
        ("jdq", D * 6),
        ("fext", D * 6),
        ("J", D * (6 * NV)),
        ("Jfull", D * (6 * NV)),
        ("tau", D * NV),
        ("prepared", I),
    ]


class Ctrl(ctypes.Structure):
    _fields_ = [
        ("law", I),
        ("M", D * 6),
        ("B", D * 6),
        ("K", D * 6),
        ("Kp", D * 6),
        ("Kv", D * 6),
        ("Kf", D),
        ("Kp3", D),
        ("Kd3", D),
    ]


class SwivelGeom(ctypes.Structure):
    _fields_ = [("L1", D), ("L2", D), ("Q0", D * 9), ("q_min", D * 7), ("q_max", D * 7), ("q_home", D * 7)]


class SessionState(ctypes.Structure):
    _fields_ = [
        ("arm", Arm * 2),
        ("ctrl", Ctrl * 2),
        ("blend_from", Ctrl * 2),
        ("blending", I),
        ("blend_left", I),
        ("blend_ticks", I),
        ("nworlds", I),
        ("wm", P * 2),
        ("wd", P * 2),
        ("good_q", D * (2 * NQ)),
        ("good_v", D * (2 * NQ)),
        ("op_goal_p", D * 3),
        ("op_goal_R", D * 9),
        ("op_goal_swivel", D),
        ("op_p", D * 3),
        ("op_R", D * 9),
        ("op_v", D * 3),
        ("op_w", D * 3),
        ("op_swivel", D),
        ("op_swivel_rate", D),
        ("op_wrench", D * 6),
        ("op_vel", D * 6),
        ("op_omega", D),
        ("op_dt", D),
        ("op_K", D),
        ("op_B", D),
        ("op_Kr", D),
        ("op_Br", D),
        ("op_scripted", I),
        ("op_engaged", I),
        ("telesar", I),
        ("acc_g", D),
        ("acc_bias", D),
        ("acc_noise", D),
        ("swivel", SwivelGeom),
        ("theta3", D),
        ("theta3_prev", D),
        ("theta3d", D),
        ("phi_measured", D),
        ("operator_q", D * 7),
        ("has_theta3", I),
        ("has_theta3_prev", I),
        ("has_operator_q", I),
        ("ring", P),
        ("ring_cap", I),
        ("sent", I),
        ("delay", I),
        ("deliver", P),
        ("align_active", I),
        ("align_has_R0", I),
        ("align_duration", D),
        ("align_elapsed", D),
        ("align_x0", D * 3),
        ("align_R0", D * 9),
        ("estopped", I),
        ("faulted", I),
        ("damped", I),
        ("tick", I),
        ("total_ticks", I),
        ("saturated", I),
        ("trip", I),
        ("trip_arm", I),
        ("trip_joint", I),
        ("trip_value", D),
        ("dt", D),
        ("hold_damping", D),
        ("safe_damping", D),
        ("unstable_speed", D),
        ("tel_buf", P),
        ("tel_capacity", I),
        ("tel_width", I),
        ("tel_count", I),
        ("noise", P),
        ("noise_len", I),
        ("noise_pos", I),
        ("ticks_todo", I),
        ("ticks_done", I),
        ("has_head", I),
        ("head_world", I),
        ("head_period", I),
        ("head_dof", I * 2),
        ("head_act", I * 2),
        ("head_actadr", I * 2),
        ("head_speed", D),
        ("head_accel", D),
        ("head_runaway", D),
        ("head_target", D * 2),
        ("head_velocity", D * 2),
        ("head_hold", D * 2),
        ("head_holding", I),
        ("script", P),
        ("script_rows", I),
        # network model (ts_engine.h): the ring path, the channel's counters
        ("net_on", I),
        ("net_tick", I),
        ("net_code", P),
        ("net_held_tick", I * 2),
        ("net_held", D * (2 * FRAME)),
        ("net_sent", I * 2),
        ("net_lost", I * 2),
        ("net_age", I * 2),
        # passivity (csrc/ts_passivity.c; engine/compiled.py `_passivity_in` / `_passivity_out`)
        ("pa_tool", I),
        ("pa_pf", I),
        ("pa_port", I * 2),
        ("pa_engaged", I),
        ("pa_wave_b", D),
        ("pa_e_in", D),
        ("pa_e_out", D),
        ("pa_generated", D),
        ("pa_in_m", D),
        ("pa_out_m", D),
        ("pa_in_s", D),
        ("pa_out_s", D),
        ("pa_w_m", D),
        ("pa_w_s", D),
        ("pa_dissipated", D),
        ("pa_recv_m", D),
        ("pa_recv_s", D),
        ("pa_wave_m", D * 6),
        ("pa_wave_s", D * 6),
        ("pa_has_wave_m", I),
        ("pa_has_wave_s", I),
        ("pa_cmd_x", D * 3),
        ("pa_cmd_R", D * 9),
        ("pa_has_cmd", I),
        ("pa_cmd_has_R", I),
        ("pa_drift", D * 6),
        ("pa_has_drift", I),
        ("pa_tel_buf", P),
        ("pa_tel_capacity", I),
        ("pa_tel_width", I),
        ("pa_tel_count", I),
        # operator goal speed
        ("op_max_speed", D),
    ]


#: Where `ts_snapshot_derive` (csrc/ts_snapshot.h SN_*) writes a reader's snapshot values
#: (doubles). Per arm, at SN_ARM + i * SN_ARM_STRIDE (0 master, 1 slave): q, qd, tau [nv of
#: 8], ft [6], wrist p [3] and R [9] (row-major), wxyz [4].
SN_Q, SN_QD, SN_TAU, SN_FT, SN_P, SN_R, SN_WXYZ, SN_ARM_STRIDE = 0, 8, 16, 24, 30, 33, 42, 46
SN_OP_P, SN_OP_R, SN_OP_V, SN_OP_WXYZ, SN_SWIVEL, SN_THETA3, SN_HAS_THETA3 = 92, 95, 104, 107, 111, 112, 113
SN_OPERATOR_Q, SN_HAS_OPERATOR_Q, SN_SATURATED, SN_ALIGNING = 114, 121, 122, 123
SN_TICK, SN_TOTAL_TICKS, SN_TRIP, SN_SCRIPT, SN_ERROR, SN_ERROR_DIM = 124, 125, 126, 127, 128, 134
SN_HEAD_Q, SN_HEAD_QD, SN_HEAD_SP, SN_HEAD_TAU, SN_HEAD_TARGET, SN_HEAD_HOLDING = 135, 137, 139, 141, 143, 145
SN_EYE_L, SN_EYE_R, SN_FE, SN_SIZE = 146, 153, 160, 166


class SnapSpec(ctypes.Structure):
    """ts_snapspec: what a reader's copy holds and how `ts_snapshot_derive` reads it."""

    _fields_ = [
        ("shadow", P),
        ("fk", P * 2),
        ("arm_world", I * 2),
        ("qpos", P * 2),
        ("qvel", P * 2),
        ("act", P * 2),
        ("qfrc_actuator", P * 2),
        ("cam_xpos", P * 2),
        ("cam_xmat", P * 2),
        ("has_head", I),
        ("head_world", I),
        ("head_qpos", I * 2),
        ("head_dof", I * 2),
        ("head_act", I * 2),
        ("head_cam", I * 2),
    ]


def check(lib: ctypes.CDLL) -> None:
    """Raise ImportError if the compiled library's struct layout differs from these."""
    expected = {
        0: ctypes.sizeof(Arm),
        1: ctypes.sizeof(Ctrl),
        2: ctypes.sizeof(SessionState),
        3: Arm.tau.offset,
        4: SessionState.ticks_done.offset,
        5: SessionState.ring.offset,
        6: SessionState.theta3.offset,
        7: ctypes.sizeof(SwivelGeom),
        8: Arm.s_lo.offset,
        9: SessionState.op_omega.offset,
        10: SessionState.head_target.offset,
        11: ctypes.sizeof(SnapSpec),
        12: SnapSpec.has_head.offset,
        13: SN_SIZE,
        14: SessionState.net_on.offset,  # network model
        # passivity
        40: SessionState.pa_tool.offset,
        41: FRAME,
    }
    for which, value in expected.items():
        got = lib.ts_layout_check(which)
        if got != value:
            raise ImportError(
                f"telesar engine: the compiled library's struct layout differs ({which}: {got} != {value}); "
                "rebuild it with `pip install -e .`"
            )
