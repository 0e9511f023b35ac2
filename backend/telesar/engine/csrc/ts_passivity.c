/* The passivity tools (ts_passivity.h), operation for operation as control/passivity.py:
 * numpy's dot products are OpenBLAS's (a0 b0, then fused multiply-adds: ts_dotn), its
 * element-wise operations rounded one by one (the engine is built without contraction). */
#include <math.h>
#include <string.h>

#include "ts_numeric.h"
#include "ts_passivity.h"

/* Velocities [m/s] below which a damper cannot take energy out (|v|^2 below this). */
#define V_EPS2 1e-18

/* numpy's dot of two n-vectors (OpenBLAS ddot: the first product, then fused steps). */
static double ts_dotn(const double *a, const double *b, int64_t n) {
  double s = a[0] * b[0];
  for (int64_t i = 1; i < n; i++) s = fma(a[i], b[i], s);
  return s;
}

static void reset(ts_session *s) { /* Passivity.reset */
  s->pa_e_in = s->pa_e_out = s->pa_generated = 0.0;
  s->pa_in_m = s->pa_out_m = s->pa_in_s = s->pa_out_s = 0.0;
  s->pa_w_m = s->pa_w_s = s->pa_dissipated = 0.0;
  s->pa_recv_m = s->pa_recv_s = 0.0;
  s->pa_has_wave_m = s->pa_has_wave_s = s->pa_has_cmd = s->pa_has_drift = 0;
  s->pa_engaged = 0;
}

/* Meter.add: power p_in [W] into the network at a port over one tick. */
static void meter_add(ts_session *s, int master, double p_in) {
  double e = p_in * s->dt;
  if (master) {
    s->pa_e_in += e;
    if (e > 0) s->pa_in_m += e;
    else s->pa_out_m -= e;
  } else {
    s->pa_e_out -= e;
    if (e > 0) s->pa_in_s += e;
    else s->pa_out_s -= e;
  }
}

/* _shift: the pose (x[nx], R if has_R) moved by the task vector d (position, rotation). */
static void shift(const double *x, const double *R, int has_R, int64_t nx, const double *d, double *ox,
                  double *oR) {
  for (int64_t k = 0; k < nx; k++) ox[k] = x[k] + d[k];
  if (has_R) {
    double E[9];
    ts_exp3(d + 3, E);
    ts_matmul(E, R, oR);
  }
}

/* _diff: the task vector from pose b to pose a. */
static void diff(const double *ax, const double *aR, const double *bx, const double *bR, int has_R,
                 int64_t nx, double *out) {
  for (int64_t k = 0; k < nx; k++) out[k] = ax[k] - bx[k];
  if (has_R) {
    double M[9];
    ts_matmul_bt(aR, bR, M);
    ts_log3(M, out + 3);
  }
}

void ts_pa_outgoing(ts_session *s, double *from_master, double *from_slave) {
  if (s->pa_tool == TS_PA_TDPA) {
    from_master[F_ENERGY] = s->pa_in_m;
    from_slave[F_ENERGY] = s->pa_in_s;
    from_master[F_HAS_ENERGY] = from_slave[F_HAS_ENERGY] = 1.0;
  } else if (s->pa_tool == TS_PA_WAVE) {
    if (s->pa_has_wave_m) {
      memcpy(from_master + F_WAVE, s->pa_wave_m, (size_t)s->arm[0].dim * sizeof(double));
      from_master[F_HAS_WAVE] = 1.0;
    }
    if (s->pa_has_wave_s) {
      memcpy(from_slave + F_WAVE, s->pa_wave_s, (size_t)s->arm[1].dim * sizeof(double));
      from_slave[F_HAS_WAVE] = 1.0;
    }
  }
}

/* _position_force: meter (and TDPA) the direct position-force channel. */
static void position_force(ts_session *s, double *to_master, double *to_slave) {
  const ts_arm *ma = &s->arm[0], *sa = &s->arm[1];
  int64_t dm = ma->dim, ds = sa->dim, nx = sa->task_kind == TS_TASK_ARC ? 1 : 3;
  int tdpa = s->pa_tool == TS_PA_TDPA;
  double dt = s->dt, f_m[6] = {0};
  const double *v_m = ma->xd;
  for (int64_t k = 0; k < dm; k++) f_m[k] = -to_master[F_FORCE + k]; /* F_e of the slave, as received */
  double p_in_m = ts_dotn(f_m, v_m, dm);
  if (tdpa && -p_in_m > 0) {
    double allow = ts_py_max(s->pa_recv_s - s->pa_out_m, 0.0) / dt;
    double vv = ts_dotn(v_m, v_m, dm);
    if (-p_in_m > allow && vv > V_EPS2) { /* impedance-type: more resistance along the motion */
      double alpha = (-p_in_m - allow) / vv;
      for (int64_t k = 0; k < dm; k++) f_m[k] = f_m[k] + alpha * v_m[k];
      s->pa_dissipated += (-p_in_m - allow) * dt;
      p_in_m = -allow;
    }
  }
  if (tdpa) s->pa_w_m = s->pa_recv_s - s->pa_out_m - ts_py_max(-p_in_m, 0.0) * dt;
  meter_add(s, 1, p_in_m);
  /* slave port: the commanded pose's step this tick, against F_e */
  double f_e[6] = {0}, neg[6] = {0}, raw_x[3] = {0}, raw_R[9] = {0}, step[6] = {0};
  for (int64_t k = 0; k < ds; k++) f_e[k] = -sa->fext[k];
  if (!s->pa_has_drift) {
    memset(s->pa_drift, 0, sizeof s->pa_drift);
    s->pa_has_drift = 1;
  }
  int has_R = to_slave[F_HAS_R] != 0.0;
  for (int64_t k = 0; k < ds; k++) neg[k] = -s->pa_drift[k];
  shift(to_slave + F_X, to_slave + F_R, has_R, nx, neg, raw_x, raw_R);
  double prev_x[3], prev_R[9];
  int prev_has_R = has_R;
  if (s->pa_has_cmd) {
    memcpy(prev_x, s->pa_cmd_x, sizeof prev_x);
    memcpy(prev_R, s->pa_cmd_R, sizeof prev_R);
    prev_has_R = (int)s->pa_cmd_has_R;
  } else {
    memcpy(prev_x, raw_x, sizeof prev_x);
    memcpy(prev_R, raw_R, sizeof prev_R);
  }
  diff(raw_x, raw_R, prev_x, prev_R, has_R && prev_has_R, nx, step);
  double p_out_s = ts_dotn(f_e, step, ds) / dt;
  if (tdpa) {
    double allow = ts_py_max(s->pa_recv_m - s->pa_out_s, 0.0) / dt;
    double ff = ts_dotn(f_e, f_e, ds);
    if (p_out_s > allow && ff > 1e-18) { /* admittance-type: hold the command back along F_e */
      double beta = (p_out_s - allow) * dt / ff;
      for (int64_t k = 0; k < ds; k++) s->pa_drift[k] = s->pa_drift[k] + beta * f_e[k];
      for (int64_t k = 0; k < ds; k++) step[k] = step[k] - beta * f_e[k];
      s->pa_dissipated += (p_out_s - allow) * dt;
      p_out_s = allow;
    }
    s->pa_w_s = s->pa_recv_m - s->pa_out_s - ts_py_max(p_out_s, 0.0) * dt;
  }
  meter_add(s, 0, -p_out_s);
  shift(prev_x, prev_R, prev_has_R, nx, step, s->pa_cmd_x, s->pa_cmd_R);
  s->pa_has_cmd = 1;
  s->pa_cmd_has_R = prev_has_R;
  memcpy(to_slave + F_X, s->pa_cmd_x, (size_t)nx * sizeof(double));
  if (prev_has_R) memcpy(to_slave + F_R, s->pa_cmd_R, sizeof s->pa_cmd_R);
  to_slave[F_HAS_R] = prev_has_R ? 1.0 : 0.0;
  for (int64_t k = 0; k < dm; k++) to_master[F_FORCE + k] = -f_m[k];
}

/* _wave: the wave transform of the position-force channel. */
static void wave(ts_session *s, double *to_master, double *to_slave) {
  const ts_arm *ma = &s->arm[0], *sa = &s->arm[1];
  int64_t dim = ma->dim, nx = sa->task_kind == TS_TASK_ARC ? 1 : 3;
  double b[6] = {0}, r[6] = {0}, f_m[6] = {0}, f_s[6] = {0}, xd_sd[6] = {0}, zero[6] = {0};
  for (int64_t k = 0; k < dim; k++) b[k] = s->pa_wave_b;
  if (dim == 6)
    for (int k = 3; k < 6; k++) b[k] *= 0.01;
  for (int64_t k = 0; k < dim; k++) r[k] = sqrt(2.0 * b[k]);
  /* master: F_m = b Xd_m - sqrt(2b) v_received; u = sqrt(2b) Xd_m - v_received */
  const double *v_recv = to_master[F_HAS_WAVE] != 0.0 ? to_master + F_WAVE : zero;
  const double *v_m = ma->xd;
  for (int64_t k = 0; k < dim; k++) f_m[k] = b[k] * v_m[k] - r[k] * v_recv[k];
  for (int64_t k = 0; k < dim; k++) s->pa_wave_m[k] = r[k] * v_m[k] - v_recv[k];
  s->pa_has_wave_m = 1;
  meter_add(s, 1, ts_dotn(f_m, v_m, dim));
  /* slave: Xd_sd = (sqrt(2b) u - F_s) / b; v = u - sqrt(2/b) F_s; the command integrates Xd_sd */
  const double *u_recv = to_slave[F_HAS_WAVE] != 0.0 ? to_slave + F_WAVE : zero;
  for (int64_t k = 0; k < dim; k++) f_s[k] = -sa->fext[k];
  for (int64_t k = 0; k < dim; k++) xd_sd[k] = (r[k] * u_recv[k] - f_s[k]) / b[k];
  for (int64_t k = 0; k < dim; k++) s->pa_wave_s[k] = u_recv[k] - sqrt(2.0 / b[k]) * f_s[k];
  s->pa_has_wave_s = 1;
  meter_add(s, 0, -ts_dotn(f_s, xd_sd, dim));
  if (!s->pa_has_cmd) {
    memcpy(s->pa_cmd_x, to_slave + F_X, (size_t)nx * sizeof(double));
    memcpy(s->pa_cmd_R, to_slave + F_R, sizeof s->pa_cmd_R);
    s->pa_cmd_has_R = to_slave[F_HAS_R] != 0.0;
    s->pa_has_cmd = 1;
  }
  double d[6], x[3], R[9];
  for (int64_t k = 0; k < dim; k++) d[k] = xd_sd[k] * s->dt;
  shift(s->pa_cmd_x, s->pa_cmd_R, (int)s->pa_cmd_has_R, nx, d, x, R);
  memcpy(s->pa_cmd_x, x, sizeof x);
  if (s->pa_cmd_has_R) memcpy(s->pa_cmd_R, R, sizeof R);
  memcpy(to_slave + F_X, x, (size_t)nx * sizeof(double));
  if (s->pa_cmd_has_R) memcpy(to_slave + F_R, R, sizeof R);
  to_slave[F_HAS_R] = s->pa_cmd_has_R ? 1.0 : 0.0;
  memcpy(to_slave + F_XD, xd_sd, (size_t)dim * sizeof(double));
  for (int64_t k = 0; k < dim; k++) to_master[F_FORCE + k] = -f_m[k];
}

void ts_pa_incoming(ts_session *s, double *to_master, double *to_slave, int engaged) {
  if (s->pa_tool == TS_PA_NONE) return;
  if (!engaged) {
    if (s->pa_engaged) reset(s);
    return;
  }
  s->pa_engaged = 1;
  if (s->pa_tool == TS_PA_TDPA) { /* the master's inflow arrives at the slave, the slave's at the master */
    if (to_slave[F_HAS_ENERGY] != 0.0) s->pa_recv_m = to_slave[F_ENERGY];
    if (to_master[F_HAS_ENERGY] != 0.0) s->pa_recv_s = to_master[F_ENERGY];
  }
  if (!s->pa_pf) return;
  if (s->pa_tool == TS_PA_WAVE) wave(s, to_master, to_slave);
  else position_force(s, to_master, to_slave);
}

void ts_pa_port(ts_session *s, int side, const ts_arm *a, double *f) {
  if (!s->pa_engaged) return;
  int master = side == 0;
  const double *v = a->xd;
  int64_t n = a->dim;
  double p_out = ts_dotn(f, v, n); /* power the network puts into the arm [W] */
  if (s->pa_tool == TS_PA_TDPA) {
    double out = master ? s->pa_out_m : s->pa_out_s, recv = master ? s->pa_recv_s : s->pa_recv_m;
    double allow = ts_py_max(recv - out, 0.0) / s->dt; /* largest power the port may put out [W] */
    double vv = ts_dotn(v, v, n);
    if (p_out > allow && vv > V_EPS2) {
      double alpha = (p_out - allow) / vv; /* adaptive damping [N s/m] */
      for (int64_t k = 0; k < n; k++) f[k] = f[k] - alpha * v[k];
      s->pa_dissipated += (p_out - allow) * s->dt;
      p_out = allow;
    }
    double w = recv - out - ts_py_max(p_out, 0.0) * s->dt;
    if (master) s->pa_w_m = w;
    else s->pa_w_s = w;
  }
  meter_add(s, master, -p_out);
}

void ts_pa_close_tick(ts_session *s) {
  if (s->pa_engaged) s->pa_generated = ts_py_max(s->pa_generated, s->pa_e_out - s->pa_e_in);
  if (!s->pa_tel_buf) return;
  double *row = s->pa_tel_buf + (s->pa_tel_count % s->pa_tel_capacity) * s->pa_tel_width;
  row[0] = (double)s->tick * s->dt;
  row[1] = s->pa_e_in;
  row[2] = s->pa_e_out;
  row[3] = s->pa_generated;
  row[4] = s->pa_w_m;
  row[5] = s->pa_w_s;
  row[6] = (double)s->net_age[0]; /* the channel's counters (network model, ts_network.c) */
  row[7] = (double)s->net_age[1];
  row[8] = (double)s->net_lost[0];
  row[9] = (double)s->net_lost[1];
  s->pa_tel_count++;
}
