/* The compiled control tick of a telesar session (see telesar/engine/__init__.py).
 *
 * Every struct here is mirrored field by field by a ctypes Structure in
 * telesar/engine/layout.py; only double, int64_t and pointers are used, so that both sides
 * agree on the layout without padding rules. ts_layout_check() lets Python verify it.
 * Units: SI (m, rad, N, N m, s); 6-vectors are (linear, angular) in the arm's shoulder frame
 * unless a comment says otherwise.
 */
#ifndef TS_ENGINE_H
#define TS_ENGINE_H

#include <stdint.h>

#include <mujoco/mujoco.h>

#include "ts_rotation.h" /* ts_log3, ts_exp3: Pinocchio's rotation vector */

#ifndef M_PI
#define M_PI 3.14159265358979323846 /* -std=c11 does not define it */
#endif

#define TS_ABI 1
#define TS_NV 8     /* largest number of controller joints of one arm */
#define TS_NQ 48    /* largest qpos / qvel size of one plant world */
#define TS_FRAME 40 /* doubles per channel frame (offsets F_* below) */
/* Channel frame offsets: pose x [m] (3, or 1 for the arc task), R (9, row-major), xd (dim),
 * force (dim), theta3 [rad], theta3d [rad/s] and two flags; the passivity tools' sender
 * energy [J] (TDPA) and wave variable [sqrt(W)] (dim), each with a flag. */
enum {
  F_X = 0, F_R = 3, F_XD = 12, F_FORCE = 18, F_TH3 = 24, F_TH3D = 25, F_HAS_TH3 = 26, F_HAS_R = 27,
  F_ENERGY = 28, F_HAS_ENERGY = 29, F_WAVE = 30, F_HAS_WAVE = 36
};
#define TS_SCRIPT 20 /* doubles per scripted operator target: p[3], R[9], v[3], w[3], swivel, rate */
#define TS_NET_RING 4096 /* network model: frames of the ring per direction (network.RING) */
/* network model: net_code bits, per tick and direction (sim/channel.py SENT, LOST, IDEAL) */
enum { TS_NET_SENT = 1, TS_NET_LOST = 2, TS_NET_IDEAL = 4 };

enum { TS_LAW_IMPEDANCE = 0, TS_LAW_SYMMETRIC = 1, TS_LAW_FORCE_FEEDBACK = 2 };
enum { TS_TASK_WRIST = 0, TS_TASK_ARC = 1 };

/* Why a tick tripped the session's fault (Python formats the message). */
enum {
  TS_TRIP_NONE = 0,
  TS_TRIP_TORQUE = 1,    /* non-finite torque command */
  TS_TRIP_NONFINITE = 2, /* world `trip_arm` became non-finite (restored) */
  TS_TRIP_SPEED = 3,     /* arm `trip_arm` joint `trip_joint` faster than UNSTABLE_SPEED */
  TS_TRIP_PINNED = 4,    /* arm `trip_arm` joint `trip_joint` pinned at its torque limit */
  TS_TRIP_ENERGY = 5,    /* arm `trip_arm` kinetic energy `trip_value` too large */
  TS_TRIP_HEAD = 6       /* head joint `trip_joint` (0 pan, 1 tilt) at `trip_value` rad/s */
};

/* One arm: its controller's nominal model, task, plant binding, sensors, safety layer. */
typedef struct {
  /* nominal model of the controllers (own MjModel/MjData, never the plant's) */
  mjModel *m;
  mjData *d;
  int64_t nv;          /* controller joints (reduced model) */
  int64_t nvm;         /* dofs of the nominal MjModel */
  int64_t dof[TS_NV];  /* controller joint -> nominal dof (= qpos address: hinges) */
  int64_t site;        /* task site in the nominal model */
  int64_t site_body;
  int64_t payload_body; /* -1: none */
  double payload_mass;  /* [kg] the dynamic model's payload (0: none) */
  double payload_inertia[3];
  double damping[TS_NV], frictionloss[TS_NV], tau_max[TS_NV];
  /* task */
  int64_t task_kind, dim, nact, all_active, has_offset;
  int64_t active[TS_NV];
  double offset[3];
  int64_t arc_joint;
  double arc_gain;
  int64_t has_wire, pd_joint; /* pd_joint -1: none */
  double wire_force[3];       /* known wire pull at the wrist [N], shoulder frame */
  /* plant binding */
  mjModel *pm;
  mjData *pd;
  int64_t qpos_adr[TS_NV], dof_adr[TS_NV], act_id[TS_NV];
  int64_t ft_force_adr, ft_torque_adr, ft_site, wrist_site, ft_body, wire_body;
  double calib_mass, calib_com[3], gravity[3];
  double wire_wrench[6]; /* applied to wire_body every tick (world axes), if has_wire */
  double enc_res[TS_NV]; /* encoder resolution [rad] */
  /* wrist F/T sensor (1st-order low-pass) */
  double ft_alpha, ft_y[6], ft_last_true[6], ft_noise[6];
  int64_t ft_primed, ft_noisy;
  /* safety layer */
  double s_lo[TS_NV], s_hi[TS_NV], s_vmax[TS_NV], s_k[TS_NV], s_d[TS_NV], s_dv[TS_NV];
  int64_t pinned[TS_NV];
  int64_t saturated, s_tick;
  /* this tick's measurement and command */
  double q[TS_NV], qd[TS_NV];
  double x[3], R[9], xd[6], jdq[6], fext[6];
  double J[6 * TS_NV];     /* dim x nact, row-major */
  double Jfull[6 * TS_NV]; /* 6 x nv, row-major */
  double tau[TS_NV];       /* shaped command [N m] */
  int64_t prepared;        /* the nominal data is at (q, qd) with the payload */
} ts_arm;

/* One side controller's law and parameters (the selected entries of the 6-vectors). */
typedef struct {
  int64_t law;
  double M[6], B[6], K[6], Kp[6], Kv[6];
  double Kf, Kp3, Kd3;
} ts_ctrl;

/* The swivel IK geometry (kinematics/swivel.py ArmGeometry), row-major Q0. */
typedef struct {
  double L1, L2, Q0[9], q_min[7], q_max[7], q_home[7];
} ts_swivel_geom;

typedef struct {
  ts_arm arm[2]; /* master, slave */
  ts_ctrl ctrl[2];       /* the law in force: master, slave */
  ts_ctrl blend_from[2]; /* the law being blended out */
  int64_t blending, blend_left, blend_ticks;
  /* plant worlds (the MjModel/MjData objects the Session holds) */
  int64_t nworlds;
  mjModel *wm[2];
  mjData *wd[2];
  double good_q[2 * TS_NQ];
  double good_v[2 * TS_NQ];
  /* operator: smoothed target and the hand impedance on the master grip */
  double op_goal_p[3], op_goal_R[9], op_goal_swivel;
  double op_p[3], op_R[9], op_v[3], op_w[3], op_swivel, op_swivel_rate;
  double op_wrench[6], op_vel[6];
  double op_omega, op_dt, op_K, op_B, op_Kr, op_Br;
  int64_t op_scripted, op_engaged;
  /* elbow accelerometer and swivel IK (telesar scenario) */
  int64_t telesar;
  double acc_g, acc_bias, acc_noise;
  ts_swivel_geom swivel;
  double theta3, theta3_prev, theta3d, phi_measured, operator_q[7];
  int64_t has_theta3, has_theta3_prev, has_operator_q;
  /* channel: ring of frames, both directions; send index of each frame = count - 1 */
  double *ring;      /* 2 x ring_cap x TS_FRAME: [0] to the slave, [1] to the master */
  int64_t ring_cap, sent, delay;
  int64_t *deliver;  /* optional: per tick of the batch, 2 send indices (to slave, to master) */
  /* aligner */
  int64_t align_active, align_has_R0;
  double align_duration, align_elapsed, align_x0[3], align_R0[9];
  /* status */
  int64_t estopped, faulted, damped, tick, total_ticks, saturated;
  int64_t trip, trip_arm, trip_joint;
  double trip_value;
  /* constants */
  double dt, hold_damping, safe_damping, unstable_speed;
  /* telemetry ring buffer (numpy array, capacity x width) and the noise buffer */
  double *tel_buf;
  int64_t tel_capacity, tel_width, tel_count;
  double *noise;
  int64_t noise_len, noise_pos;
  int64_t ticks_todo, ticks_done;
  /* the slave's stereo head (sim/head.py Head): its servo (intvelocity actuators) is in the
   * plant world `head_world`; the tick sets the set-points' rates [rad/s] every head_period
   * ticks and checks for a runaway. Joints 0 pan, 1 tilt. */
  int64_t has_head, head_world, head_period;
  int64_t head_dof[2], head_act[2], head_actadr[2]; /* qvel, ctrl and act addresses */
  double head_speed, head_accel, head_runaway;      /* SPEED_LIMIT, ACCEL_LIMIT, RUNAWAY_SPEED */
  double head_target[2];   /* [rad] the clamped operator input */
  double head_velocity[2]; /* [rad/s] the rate command in force */
  double head_hold[2];     /* [rad] the brake's set-point, if head_holding */
  int64_t head_holding;
  /* optional scripted operator target (Session.set_operator_script): row k of the batch,
   * if k < script_rows, is Operator.set_target's at the start of its tick */
  double *script;
  int64_t script_rows;
  /* network model (sim/channel.py, sim/network.py; ts_network.c). With net_on, the ring
   * holds TS_NET_RING frames per direction, each at its send tick % TS_NET_RING (sent ==
   * net_tick), and per tick k of the batch and direction d, deliver[2k + d] is the send
   * tick of the frame delivered and net_code[2k + d] what the link did (TS_NET_*); the
   * frame delivered last is kept (net_held), as it may be older than the ring. Without
   * it: the fixed delay line above. Both keep the channel's tick, per direction (0 to
   * the slave, 1 to the master) the packets offered and lost and the age [ticks] of the
   * frame delivered (the energy telemetry row's ages and losses: ts_pa_close_tick). */
  int64_t net_on, net_tick;
  int64_t *net_code;
  int64_t net_held_tick[2];
  double net_held[2 * TS_FRAME];
  int64_t net_sent[2], net_lost[2], net_age[2];
  /* passivity (control/passivity.py Passivity, ts_passivity.c): the tool, the meters [J],
   * the TDPA observers' received energies, the wave memory, the position-force command
   * pose and TDPA drift; the energy telemetry ring (sim/session.py ENERGY_FIELDS) */
  int64_t pa_tool;    /* TS_PA_NONE, _METER, _TDPA, _WAVE */
  int64_t pa_pf;      /* the law is position-force */
  int64_t pa_port[2]; /* the controllers in force have a port (master, slave) */
  int64_t pa_engaged;
  double pa_wave_b;   /* [N s/m] */
  double pa_e_in, pa_e_out, pa_generated, pa_in_m, pa_out_m, pa_in_s, pa_out_s;
  double pa_w_m, pa_w_s, pa_dissipated, pa_recv_m, pa_recv_s;
  double pa_wave_m[6], pa_wave_s[6]; /* waves to send next tick */
  int64_t pa_has_wave_m, pa_has_wave_s;
  double pa_cmd_x[3], pa_cmd_R[9]; /* the slave's commanded pose (position-force) */
  int64_t pa_has_cmd, pa_cmd_has_R;
  double pa_drift[6]; /* TDPA: displacement the slave controller removed */
  int64_t pa_has_drift;
  double *pa_tel_buf;
  int64_t pa_tel_capacity, pa_tel_width, pa_tel_count;
  /* operator goal speed: the cap of the target's speed [m/s] the goal in force set
   * (Operator.max_speed: TS_MAX_TARGET_SPEED, or lower for a goal's max_speed / ramp_time) */
  double op_max_speed;
} ts_session;

int ts_abi(void);
int ts_header_version(void);
int ts_library_version(void);
int64_t ts_layout_check(int64_t which);

/* Arm algebra on the nominal model, for tests and the tick. q, qd, qdd: nv each.
 * Outputs (nullable): p[3], R[9], J[6 nv], jdq[6] (task site, shoulder frame, linear part
 * at the site), tau[nv] = RNEA(q, qd, qdd) with armature, g[nv], M[nv nv]. */
void ts_arm_algebra(ts_arm *a, const double *q, const double *qd, const double *qdd, int64_t payload,
                    double *p, double *R, double *J, double *jdq, double *tau, double *g, double *M);

/* The tick's arm algebra on the nominal model (ts_algebra.c). The task state of the arm's
 * measurement (a->q, a->qd) fills x, R, xd, J, jdq, Jfull and prepares the nominal data
 * for ts_arm_rnea; gravity and mass are at q, of the payload (1) or nominal (0) model. */
void ts_arm_task_state(ts_arm *a);
void ts_arm_rnea(ts_arm *a, const double *qdd, double *tau);
void ts_arm_gravity(ts_arm *a, const double *q, int payload, double *g);
void ts_arm_mass(ts_arm *a, const double *q, int payload, double *M);
void ts_arm_jacobian_full(ts_arm *a, double *Jfull);
void ts_arm_jdot_qdot(ts_arm *a, const double *qd, double *jdq);

/* Fault the session (the first reason of a batch is the one reported; no-op if faulted). */
void ts_trip(ts_session *s, int64_t code, int64_t arm, int64_t joint, double value);

/* The head's rate command (Head.command) and runaway check (Head.check): ts_head.c. */
void ts_head_command(ts_session *s);
void ts_head_check(ts_session *s);

/* Run ticks_todo ticks of each session, in order; a session stops early after a tick that
 * tripped a fault. The ticks run are in ticks_done. */
void ts_run(ts_session **sessions, int64_t count);

/* Exact save / restore of an MjData: the header before `buffer`, the buffer and the used
 * arena. ts_save_data returns the bytes needed (out NULL or too small: nothing written);
 * ts_load_data returns 0, or -1 for a blob of another model. */
int64_t ts_save_data(const mjData *d, char *out, int64_t cap);
int64_t ts_load_data(mjData *d, const char *in, int64_t len);

/* network model (ts_network.c): the frames delivered this tick (tick index k of the batch;
 * this tick's frames are in the ring) and the channel's counters. */
void ts_net_deliver(ts_session *s, int64_t k, const double **to_slave, const double **to_master);
void ts_net_fixed_delay(ts_session *s);

/* n mj_steps of each of `count` worlds and nothing else (the physics floor, benchmarks). */
void ts_step_worlds(mjModel **m, mjData **d, int64_t count, int64_t n);

#endif
