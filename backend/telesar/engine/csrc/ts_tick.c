/* The control tick of a session, as telesar/sim/session.py Session._tick runs it.
 *
 * Per tick: operator target filter -> measurements (encoders, wrist F/T with tool
 * compensation and low-pass, task state on the nominal model) -> elbow accelerometer and
 * swivel IK (telesar) -> channel (delay ring) -> aligner -> law (impedance with the 7-DOF
 * modified scheme, symmetric, force feedback), bumpless blend, hold damping, finite check
 * -> safety shaping -> torques, hand and wire wrenches -> mj_step of each plant world ->
 * state watchdogs -> telemetry row. The head's rate command runs first at its period
 * boundaries, its runaway check with the watchdogs (ts_head.c). Inputs, the operator watchdog, scheduled inputs and
 * recording happen in Python between calls (the batch ends where one is due).
 */
#include <math.h>
#include <string.h>

#include "ts_engine.h"
#include "ts_kernels.h"
#include "ts_numeric.h"
#include "ts_passivity.h"
#include "ts_safety.h"



/* ---- channel frames -------------------------------------------------------------------- */

static void frame_from_arm(double *f, const ts_arm *a, const double *force, int has_th3, double th3,
                           double th3d) {
  memset(f, 0, TS_FRAME * sizeof(double));
  int64_t dim = a->dim, nx = a->task_kind == TS_TASK_ARC ? 1 : 3;
  memcpy(f + F_X, a->x, (size_t)nx * sizeof(double));
  if (a->task_kind == TS_TASK_WRIST) {
    memcpy(f + F_R, a->R, 9 * sizeof(double));
    f[F_HAS_R] = 1.0;
  }
  memcpy(f + F_XD, a->xd, (size_t)dim * sizeof(double));
  memcpy(f + F_FORCE, force, (size_t)dim * sizeof(double));
  f[F_HAS_TH3] = has_th3 ? 1.0 : 0.0;
  f[F_TH3] = th3;
  f[F_TH3D] = th3d;
}

/* ---- task-space helpers (control/task.py) ---------------------------------------------- */
static void mat_mul_t(const double *A, const double *B, double *C) { /* C = A B^T */
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double s = 0.0;
      for (int k = 0; k < 3; k++) s += A[3 * i + k] * B[3 * j + k];
      C[3 * i + j] = s;
    }
}

static void mat_mul(const double *A, const double *B, double *C) {
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double s = 0.0;
      for (int k = 0; k < 3; k++) s += A[3 * i + k] * B[3 * k + j];
      C[3 * i + j] = s;
    }
}

/* Task error of the arm's state from a pose (x, R; R NULL for 1-D tasks). */
static void task_error(const ts_arm *a, const double *x, const double *R, int has_R, double *e) {
  if (a->task_kind == TS_TASK_ARC || !has_R) {
    int64_t nx = a->task_kind == TS_TASK_ARC ? 1 : 3;
    for (int64_t k = 0; k < nx; k++) e[k] = a->x[k] - x[k];
    return;
  }
  double RRt[9];
  for (int k = 0; k < 3; k++) e[k] = a->x[k] - x[k];
  mat_mul_t(a->R, R, RRt);
  ts_log3(RRt, e + 3);
}

/* J_full^T w over all joints (what Newton-Euler with F_EXT accounts for). */
static void generalized(const ts_arm *a, const double *f, double *tau);

/* Joint torques that realise a task force with the active joints only. */
static void actuate(const ts_arm *a, const double *f, double *tau) {
  int64_t nv = a->nv;
  for (int64_t i = 0; i < nv; i++) tau[i] = 0.0;
  if (a->task_kind == TS_TASK_ARC) {
    tau[a->arc_joint] = a->arc_gain * f[0];
    return;
  }
  for (int64_t c = 0; c < a->nact; c++) {
    double s = 0.0;
    for (int r = 0; r < 6; r++) s += a->J[r * a->nact + c] * f[r];
    tau[a->active[c]] = s;
  }
}

static void generalized(const ts_arm *a, const double *f, double *tau) {
  if (a->task_kind == TS_TASK_ARC) {
    actuate(a, f, tau);
    return;
  }
  for (int64_t i = 0; i < a->nv; i++) {
    double s = 0.0;
    for (int r = 0; r < 6; r++) s += a->Jfull[r * a->nv + i] * f[r];
    tau[i] = s;
  }
}

/* tau -= J_full[:3]^T wire_force (the known wire pull, master). */
static void minus_wire(const ts_arm *a, double *tau) {
  if (!a->has_wire) return;
  for (int64_t i = 0; i < a->nv; i++) {
    double s = 0.0;
    for (int r = 0; r < 3; r++) s += a->Jfull[r * a->nv + i] * a->wire_force[r];
    tau[i] -= s;
  }
}

/* ---- eq 10: thetadd = J^-1 rhs, damped least squares near a singularity ---------------- */
#define SINGULAR_QDD 500.0
#define SINGULAR_DAMPING 1e-4

/* Solve A x = b (n x n, row-major) by LU with partial pivoting (LAPACK dgesv's algorithm).
 * A singular A gives non-finite values, like the gufunc without checks. */
static void lu_solve(const double *Ain, const double *b, double *x, int64_t n) {
  double A[36];
  int64_t piv[6];
  memcpy(A, Ain, (size_t)(n * n) * sizeof(double));
  memcpy(x, b, (size_t)n * sizeof(double));
  for (int64_t k = 0; k < n; k++) {
    int64_t p = k;
    double best = fabs(A[k * n + k]);
    for (int64_t i = k + 1; i < n; i++)
      if (fabs(A[i * n + k]) > best) best = fabs(A[i * n + k]), p = i;
    piv[k] = p;
    if (p != k) {
      for (int64_t j = 0; j < n; j++) {
        double t = A[k * n + j];
        A[k * n + j] = A[p * n + j];
        A[p * n + j] = t;
      }
      double t = x[k];
      x[k] = x[p];
      x[p] = t;
    }
    double inv = 1.0 / A[k * n + k];
    for (int64_t i = k + 1; i < n; i++) {
      double l = A[i * n + k] * inv;
      A[i * n + k] = l;
      for (int64_t j = k + 1; j < n; j++) A[i * n + j] -= l * A[k * n + j];
      x[i] -= l * x[k];
    }
  }
  (void)piv;
  for (int64_t i = n - 1; i >= 0; i--) {
    double s = x[i];
    for (int64_t j = i + 1; j < n; j++) s -= A[i * n + j] * x[j];
    x[i] = s / A[i * n + i];
  }
}

static void solve_task(const double *J, int64_t rows, int64_t cols, const double *rhs, double *qdd) {
  if (rows == cols) {
    lu_solve(J, rhs, qdd, rows);
    double s = 0.0;
    for (int64_t i = 0; i < cols; i++) s += qdd[i] * qdd[i];
    if (isfinite(s) && s <= SINGULAR_QDD * SINGULAR_QDD) return;
  }
  double JJt[36], y[6];
  for (int64_t i = 0; i < rows; i++)
    for (int64_t j = 0; j < rows; j++) {
      double s = 0.0;
      for (int64_t k = 0; k < cols; k++) s += J[i * cols + k] * J[j * cols + k];
      JJt[i * rows + j] = s + (i == j ? SINGULAR_DAMPING : 0.0);
    }
  lu_solve(JJt, rhs, y, rows);
  for (int64_t k = 0; k < cols; k++) {
    double s = 0.0;
    for (int64_t i = 0; i < rows; i++) s += J[i * cols + k] * y[i];
    qdd[k] = s;
  }
}

/* ---- the laws (control/impedance.py, symmetric.py, force_feedback.py, position.py) ----- */
#define FRICTION_VELOCITY 0.02

static void gravity_compensation(ts_arm *a, double *tau) {
  ts_arm_gravity(a, a->q, 0, tau); /* the nominal (CAD) model: no payload */
  minus_wire(a, tau);
}

static void pd_roll(const ts_arm *a, const ts_ctrl *c, const double *remote, double *tau) {
  int64_t j = a->pd_joint;
  if (j < 0 || remote[F_HAS_TH3] == 0.0) return;
  double ref_d = remote[F_TH3D];
  double err = ts_py_mod(remote[F_TH3] - a->q[j] + M_PI, 2.0 * M_PI) - M_PI;
  tau[j] += c->Kp3 * err + c->Kd3 * (ref_d - a->qd[j]);
}

/* One side's torque [N m] (master: side 0). The nominal data is at the measurement. `port`:
 * the session whose passivity port the coupling force goes through (ts_pa_port), or NULL. */
static void law_torque(ts_arm *a, const ts_ctrl *c, int side, const double *remote, double *tau,
                       ts_session *port) {
  int64_t dim = a->dim, nv = a->nv;
  double e[6], f[6], t2[TS_NV];
  int has_R = remote[F_HAS_R] != 0.0;
  if (c->law == TS_LAW_IMPEDANCE) {
    double xdd[6], rhs[6], qa[TS_NV], qdd[TS_NV];
    task_error(a, remote + F_X, remote + F_R, has_R, e);
    if (port) { /* the coupling to the other arm through a passivity port */
      for (int64_t k = 0; k < dim; k++) f[k] = -c->B[k] * (a->xd[k] - remote[F_XD + k]) - c->K[k] * e[k];
      ts_pa_port(port, side, a, f);
    }
    for (int64_t k = 0; k < dim; k++) {
      double ed = a->xd[k] - remote[F_XD + k];
      if (port) {
        xdd[k] = (a->fext[k] + f[k]) / c->M[k];
        rhs[k] = xdd[k] - a->jdq[k];
        continue;
      }
      xdd[k] = (a->fext[k] - c->B[k] * ed - c->K[k] * e[k]) / c->M[k]; /* eq 7 */
      rhs[k] = xdd[k] - a->jdq[k];
    }
    if (a->task_kind == TS_TASK_ARC) {
      solve_task(a->J, 1, 1, rhs, qa);
      for (int64_t i = 0; i < nv; i++) qdd[i] = 0.0;
      qdd[a->arc_joint] = qa[0];
    } else if (a->all_active) {
      solve_task(a->J, 6, nv, rhs, qdd); /* eq 10 */
    } else {
      solve_task(a->J, 6, a->nact, rhs, qa); /* eq 10; thetadd_3 = 0 if excluded */
      for (int64_t i = 0; i < nv; i++) qdd[i] = 0.0;
      for (int64_t k = 0; k < a->nact; k++) qdd[a->active[k]] = qa[k];
    }
    ts_arm_rnea(a, qdd, tau);
    generalized(a, a->fext, t2);
    for (int64_t i = 0; i < nv; i++) tau[i] -= t2[i];
    for (int64_t i = 0; i < nv; i++)
      tau[i] += a->damping[i] * a->qd[i] + a->frictionloss[i] * tanh(a->qd[i] / FRICTION_VELOCITY);
    minus_wire(a, tau);
    pd_roll(a, c, remote, tau);
    return;
  }
  if (side == 0 && c->law == TS_LAW_SYMMETRIC) { /* eq 19 */
    task_error(a, remote + F_X, remote + F_R, has_R, e);
    for (int64_t k = 0; k < dim; k++) f[k] = c->Kp[k] * e[k] + c->Kv[k] * (a->xd[k] - remote[F_XD + k]);
    gravity_compensation(a, tau);
    if (port) { /* the force on the master, -F_tm, through its port */
      for (int64_t k = 0; k < dim; k++) f[k] = -f[k];
      ts_pa_port(port, side, a, f);
      actuate(a, f, t2);
      for (int64_t i = 0; i < nv; i++) tau[i] += t2[i];
      return;
    }
    actuate(a, f, t2);
    for (int64_t i = 0; i < nv; i++) tau[i] -= t2[i];
    return;
  }
  if (side == 0) { /* force feedback master, eq 24 */
    for (int64_t k = 0; k < dim; k++) f[k] = c->Kf * (a->fext[k] + remote[F_FORCE + k]);
    gravity_compensation(a, tau);
    actuate(a, f, t2);
    for (int64_t i = 0; i < nv; i++) tau[i] += t2[i];
    return;
  }
  /* position-servo slave, eqs 21 / 26 */
  task_error(a, remote + F_X, remote + F_R, has_R, e);
  for (int64_t k = 0; k < dim; k++) f[k] = c->Kp[k] * -e[k] + c->Kv[k] * (remote[F_XD + k] - a->xd[k]);
  if (port) ts_pa_port(port, side, a, f);
  gravity_compensation(a, tau);
  actuate(a, f, t2);
  for (int64_t i = 0; i < nv; i++) tau[i] += t2[i];
  pd_roll(a, c, remote, tau);
}

/* Torques off, damping on, plus gravity of the dynamic model (the master net of its wire). */
static void safe_torque(ts_session *s, ts_arm *a, double *tau) {
  double g[TS_NV];
  ts_arm_gravity(a, a->q, 1, g);
  for (int64_t i = 0; i < a->nv; i++) tau[i] = -s->safe_damping * a->tau_max[i] * a->qd[i] + g[i];
  minus_wire(a, tau);
}

/* ---- measurement ------------------------------------------------------------------------ */
static void measure(ts_session *s, ts_arm *a) {
  tk_encoders(a);
  ts_arm_task_state(a);
  const double *z = NULL;
  if (a->ft_noisy) {
    z = s->noise + s->noise_pos;
    s->noise_pos += 6;
  }
  tk_wrist_ft(a, z);
  if (a->task_kind == TS_TASK_ARC) {
    double t = 0.0;
    for (int r = 0; r < 6; r++) t += a->Jfull[r * a->nv + a->arc_joint] * a->ft_y[r];
    a->fext[0] = t / a->arc_gain;
  } else {
    memcpy(a->fext, a->ft_y, 6 * sizeof(double));
  }
}

/* Master side: the elbow accelerometer and the swivel IK give the operator's theta3. */
static void update_swivel(ts_session *s) {
  if (!s->telesar) return;
  double z = 0.0;
  if (s->acc_noise > 0.0) z = s->noise[s->noise_pos++];
  s->phi_measured = tk_accel_swivel(s, z);
  ts_arm *m = &s->arm[0];
  double q[7], E[3];
  const double *ref = s->has_operator_q ? s->operator_q : NULL;
  if (tk_swivel_ik(s, m->x, m->R, s->phi_measured, ref, q, E) != 0) return; /* keep theta3 */
  memcpy(s->operator_q, q, sizeof q);
  s->has_operator_q = 1;
  double theta3 = q[2];
  if (s->has_theta3_prev) {
    double raw = (ts_py_mod(theta3 - s->theta3_prev + M_PI, 2.0 * M_PI) - M_PI) / s->dt;
    s->theta3d += 0.1 * (raw - s->theta3d); /* ~16 Hz low-pass of the difference */
  }
  s->theta3_prev = theta3;
  s->has_theta3_prev = 1;
  s->theta3 = theta3;
  s->has_theta3 = 1;
}

/* ---- aligner (sim/align.py) -------------------------------------------------------------- */
static void align_frame(ts_session *s, const ts_arm *slave, double *f) {
  double u = s->align_elapsed / s->align_duration;
  if (u > 1.0) u = 1.0;
  double sb = 10 * pow(u, 3) - 15 * pow(u, 4) + 6 * pow(u, 5);
  double ds = (30 * pow(u, 2) - 60 * pow(u, 3) + 30 * pow(u, 4)) / s->align_duration;
  int64_t nx = slave->task_kind == TS_TASK_ARC ? 1 : 3, dim = slave->dim;
  double x[3], xd[6], dx[3];
  for (int64_t k = 0; k < nx; k++) {
    dx[k] = f[F_X + k] - s->align_x0[k];
    x[k] = s->align_x0[k] + sb * dx[k];
  }
  for (int64_t k = 0; k < dim; k++) xd[k] = sb * f[F_XD + k];
  for (int64_t k = 0; k < nx; k++) xd[k] += ds * dx[k];
  int has_R = f[F_HAS_R] != 0.0 && s->align_has_R0;
  if (has_R) {
    double RR0t[9], err[3], se[3], Rs[9], R[9];
    mat_mul_t(f + F_R, s->align_R0, RR0t);
    ts_log3(RR0t, err);
    for (int k = 0; k < 3; k++) se[k] = sb * err[k];
    ts_exp3(se, Rs);
    mat_mul(Rs, s->align_R0, R);
    memcpy(f + F_R, R, sizeof R);
    for (int k = 0; k < 3; k++) xd[3 + k] += ds * err[k];
  }
  f[F_HAS_R] = has_R ? 1.0 : 0.0;
  memcpy(f + F_X, x, (size_t)nx * sizeof(double));
  memcpy(f + F_XD, xd, (size_t)dim * sizeof(double));
  s->align_elapsed += s->dt;
  if (s->align_elapsed >= s->align_duration) s->align_active = 0;
}

void ts_trip(ts_session *s, int64_t code, int64_t arm, int64_t joint, double value) {
  if (s->faulted) return;
  s->faulted = 1;
  s->trip = code;
  s->trip_arm = arm;
  s->trip_joint = joint;
  s->trip_value = value;
}

/* ---- telemetry row (session.py _telemetry_fields order) -------------------------------- */
static void record(ts_session *s) {
  double *row = s->tel_buf + (s->tel_count % s->tel_capacity) * s->tel_width;
  int64_t c = 0;
  ts_arm *m = &s->arm[0], *sl = &s->arm[1];
  row[c++] = (double)s->tick * s->dt;
  for (int side = 0; side < 2; side++) {
    ts_arm *a = &s->arm[side];
    for (int64_t i = 0; i < a->nv; i++) row[c++] = a->q[i];
    for (int64_t i = 0; i < a->nv; i++) row[c++] = a->qd[i];
    for (int64_t i = 0; i < a->nv; i++) row[c++] = a->tau[i];
  }
  for (int side = 0; side < 2; side++) {
    ts_arm *a = &s->arm[side];
    const mjData *pd = a->pd;
    for (int k = 0; k < 3; k++) row[c++] = pd->site_xpos[3 * a->wrist_site + k];
    ts_log3(pd->site_xmat + 9 * a->wrist_site, row + c);
    c += 3;
  }
  for (int k = 0; k < 6; k++) row[c++] = m->ft_y[k];
  for (int k = 0; k < 6; k++) row[c++] = -sl->ft_y[k];
  for (int k = 0; k < 6; k++) row[c++] = s->op_wrench[k];
  for (int k = 0; k < 6; k++) row[c++] = -sl->ft_last_true[k];
  for (int64_t k = 0; k < m->dim; k++) row[c++] = m->fext[k];
  for (int64_t k = 0; k < sl->dim; k++) row[c++] = sl->fext[k];
  for (int side = 0; side < 2; side++) {
    ts_arm *a = &s->arm[side];
    int64_t nx = a->dim == 1 ? 1 : 3;
    for (int64_t k = 0; k < nx; k++) row[c++] = a->x[k];
  }
  task_error(m, sl->x, sl->R, sl->task_kind == TS_TASK_WRIST, row + c);
  c += m->dim;
  for (int k = 0; k < 3; k++) row[c++] = s->op_p[k];
  ts_log3(s->op_R, row + c);
  c += 3;
  row[c++] = s->op_swivel;
  row[c++] = s->has_theta3 ? s->theta3 : NAN;
  row[c++] = s->phi_measured;
  s->tel_count++;
}

/* Operator.set_target from a script row (TS_SCRIPT doubles): the target, and the goal at it. */
static void script_target(ts_session *s, const double *row) {
  memcpy(s->op_p, row, 3 * sizeof(double));
  memcpy(s->op_R, row + 3, 9 * sizeof(double));
  memcpy(s->op_v, row + 12, 3 * sizeof(double));
  memcpy(s->op_w, row + 15, 3 * sizeof(double));
  s->op_swivel = row[18];
  s->op_swivel_rate = row[19];
  memcpy(s->op_goal_p, row, 3 * sizeof(double));
  memcpy(s->op_goal_R, row + 3, 9 * sizeof(double));
  s->op_goal_swivel = row[18];
  s->op_scripted = 1;
}

/* ---- the tick ----------------------------------------------------------------------------- */
static void tick(ts_session *s, int64_t k) {
  ts_arm *ma = &s->arm[0], *sa = &s->arm[1];
  /* after the tick's due inputs (Python, before the batch), as Session._tick orders them */
  if (s->has_head && s->total_ticks % s->head_period == 0) ts_head_command(s);
  if (s->script && k < s->script_rows) script_target(s, s->script + k * TS_SCRIPT);
  tk_operator_advance(s);
  measure(s, ma);
  measure(s, sa);
  update_swivel(s);
  /* channel: send both frames, deliver the frame of the chosen send index each way */
  int64_t cap = s->ring_cap, idx = s->sent % cap;
  double *to_slave_ring = s->ring, *to_master_ring = s->ring + cap * TS_FRAME;
  frame_from_arm(to_slave_ring + idx * TS_FRAME, ma, ma->fext, (int)s->has_theta3, s->theta3, s->theta3d);
  frame_from_arm(to_master_ring + idx * TS_FRAME, sa, sa->fext, 0, 0.0, 0.0);
  ts_pa_outgoing(s, to_slave_ring + idx * TS_FRAME, to_master_ring + idx * TS_FRAME);
  s->sent++;
  const double *src_s, *src_m;
  if (s->net_on) {
    ts_net_deliver(s, k, &src_s, &src_m); /* network model: ts_network.c */
  } else {
    int64_t ds, dm;
    if (s->deliver) { /* a channel model's choice, clamped to the frames in the ring */
      int64_t lo = s->sent > cap ? s->sent - cap : 0, hi = s->sent - 1;
      ds = s->deliver[2 * k];
      dm = s->deliver[2 * k + 1];
      ds = ds < lo ? lo : ds > hi ? hi : ds;
      dm = dm < lo ? lo : dm > hi ? hi : dm;
    } else {
      ds = dm = s->sent - 1 - s->delay > 0 ? s->sent - 1 - s->delay : 0;
    }
    src_s = to_slave_ring + (ds % cap) * TS_FRAME;
    src_m = to_master_ring + (dm % cap) * TS_FRAME;
    ts_net_fixed_delay(s);
  }
  double to_slave[TS_FRAME], to_master[TS_FRAME];
  memcpy(to_slave, src_s, sizeof to_slave);
  memcpy(to_master, src_m, sizeof to_master);
  ts_pa_incoming(s, to_master, to_slave, !(s->align_active || s->estopped || s->faulted));
  if (s->align_active) {
    /* the slave walks to the master; the master sees itself with no force */
    align_frame(s, sa, to_slave);
    double minus_f[6];
    for (int64_t j = 0; j < ma->dim; j++) minus_f[j] = -ma->fext[j];
    frame_from_arm(to_master, ma, minus_f, 0, 0.0, 0.0);
  }
  double tm[TS_NV], ts[TS_NV];
  if (s->estopped || s->faulted) {
    safe_torque(s, ma, tm);
    safe_torque(s, sa, ts);
  } else {
    law_torque(ma, &s->ctrl[0], 0, to_master, tm, s->pa_port[0] ? s : NULL);
    law_torque(sa, &s->ctrl[1], 1, to_slave, ts, s->pa_port[1] ? s : NULL);
    if (s->blending) {
      double a = 1.0 - (double)s->blend_left / (double)s->blend_ticks, om[TS_NV], os[TS_NV];
      law_torque(ma, &s->blend_from[0], 0, to_master, om, NULL); /* the blended-out pair: no ports */
      law_torque(sa, &s->blend_from[1], 1, to_slave, os, NULL);
      for (int64_t i = 0; i < ma->nv; i++) tm[i] = a * tm[i] + (1 - a) * om[i];
      for (int64_t i = 0; i < sa->nv; i++) ts[i] = a * ts[i] + (1 - a) * os[i];
      if (--s->blend_left <= 0) s->blending = 0;
    }
    if (s->damped)
      for (int64_t i = 0; i < ma->nv; i++) tm[i] = tm[i] - s->hold_damping * ma->tau_max[i] * ma->qd[i];
    /* One sum per arm: finite iff every torque is (short of 1e308 N m). */
    if (!isfinite(ts_py_sum((int)ma->nv, tm) + ts_py_sum((int)sa->nv, ts))) {
      ts_trip(s, TS_TRIP_TORQUE, -1, -1, 0.0);
      safe_torque(s, ma, tm);
      safe_torque(s, sa, ts);
    }
  }
  /* safety layer: virtual walls, speed limits, saturation at the motor limits */
  tk_safety_shape(ma, tm, ma->tau);
  tk_safety_shape(sa, ts, sa->tau);
  s->saturated = ma->saturated || sa->saturated;
  for (int side = 0; side < 2; side++) {
    ts_arm *a = &s->arm[side];
    for (int64_t i = 0; i < a->nv; i++) a->pd->ctrl[a->act_id[i]] = a->tau[i];
  }
  tk_operator_apply(s);
  for (int side = 0; side < 2; side++) {
    ts_arm *a = &s->arm[side];
    if (a->has_wire) memcpy(a->pd->xfrc_applied + 6 * a->wire_body, a->wire_wrench, 6 * sizeof(double));
  }
  for (int64_t w = 0; w < s->nworlds; w++) mj_step(s->wm[w], s->wd[w]);
  /* state watchdogs */
  for (int64_t w = 0; w < s->nworlds; w++) {
    mjModel *m = s->wm[w];
    mjData *d = s->wd[w];
    double *gq = s->good_q + w * TS_NQ, *gv = s->good_v + w * TS_NQ;
    if (!ts_state_ok(m->nq, d->qpos, m->nv, d->qvel, d->warning[mjWARN_BADQACC].number)) {
      memcpy(d->qpos, gq, (size_t)m->nq * sizeof(double));
      memset(d->qvel, 0, (size_t)m->nv * sizeof(double));
      d->warning[mjWARN_BADQACC].number = 0;
      mj_forward(m, d);
      ts_trip(s, TS_TRIP_NONFINITE, w, -1, 0.0);
    } else {
      memcpy(gq, d->qpos, (size_t)m->nq * sizeof(double));
      memcpy(gv, d->qvel, (size_t)m->nv * sizeof(double));
    }
  }
  for (int side = 0; side < 2; side++) {
    ts_arm *a = &s->arm[side];
    double qd[TS_NV], top;
    int j;
    for (int64_t i = 0; i < a->nv; i++) qd[i] = a->pd->qvel[a->dof_adr[i]];
    if (ts_runaway((int)a->nv, qd, s->unstable_speed, &j, &top)) ts_trip(s, TS_TRIP_SPEED, side, j, top);
  }
  ts_head_check(s);
  if (!s->faulted && !s->estopped) {
    for (int side = 0; side < 2; side++) {
      int64_t joint;
      double value;
      int64_t why = tk_safety_check(&s->arm[side], s->dt, &joint, &value);
      if (why) {
        ts_trip(s, why, side, joint, value);
        break;
      }
    }
  }
  s->tick++;
  s->total_ticks++;
  record(s);
  ts_pa_close_tick(s);
}

void ts_run(ts_session **sessions, int64_t count) {
  for (int64_t i = 0; i < count; i++) {
    ts_session *s = sessions[i];
    s->ticks_done = 0;
    s->trip = TS_TRIP_NONE;
    for (int64_t k = 0; k < s->ticks_todo; k++) {
      tick(s, k);
      s->ticks_done++;
      if (s->trip != TS_TRIP_NONE) break; /* Python reports the fault, then goes on */
    }
  }
}

/* The runner's stepping (ts_runner.h): more ticks of the window Python prepared. */
int64_t ts_advance(ts_session *s, int64_t n) {
  int64_t done = 0;
  while (done < n && s->ticks_done < s->ticks_todo && s->trip == TS_TRIP_NONE) {
    tick(s, s->ticks_done);
    s->ticks_done++;
    done++;
  }
  return done;
}

/* ---- exact save / restore of an MjData (state in and out) ------------------------------- */
/* Everything before `buffer` (sizes, counters, warnings, time), the main buffer, and the used
 * part of the arena. Returns the bytes needed (out may be NULL to ask). */
int64_t ts_save_data(const mjData *d, char *out, int64_t cap) {
  size_t head = offsetof(mjData, buffer);
  int64_t need = (int64_t)(head + (size_t)d->nbuffer + d->parena);
  if (!out || cap < need) return need;
  memcpy(out, d, head);
  memcpy(out + head, d->buffer, (size_t)d->nbuffer);
  memcpy(out + head + d->nbuffer, d->arena, d->parena);
  return need;
}

int64_t ts_load_data(mjData *d, const char *in, int64_t len) {
  size_t head = offsetof(mjData, buffer);
  const mjData *h = (const mjData *)in;
  if (len < (int64_t)head || h->nbuffer != d->nbuffer || h->narena != d->narena) return -1;
  if (len != (int64_t)(head + (size_t)h->nbuffer + h->parena)) return -1;
  uintptr_t pool = d->threadpool;
  memcpy(d, in, head);
  d->threadpool = pool;
  memcpy(d->buffer, in + head, (size_t)d->nbuffer);
  memcpy(d->arena, in + head + d->nbuffer, d->parena);
  return 0;
}

/* n mj_steps of each world, nothing else: the physics floor of a tick (benchmarks). */
void ts_step_worlds(mjModel **m, mjData **d, int64_t count, int64_t n) {
  for (int64_t k = 0; k < n; k++)
    for (int64_t w = 0; w < count; w++) mj_step(m[w], d[w]);
}
