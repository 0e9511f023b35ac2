/* Kernels of the tick that mirror sim/sensors.py, kinematics/accelerometer.py,
 * sim/operator.py and sim/safety.py on the engine's structs. */
#include <math.h>
#include <string.h>

#include "ts_kernels.h"

void ts_arm_mass(ts_arm *a, const double *q, double *M);

void ts_external_wrench(const ts_arm *a, double w[6]) {
  const mjData *d = a->pd;
  const double *R = d->site_xmat + 9 * a->ft_site;
  const double *sf = d->sensordata + a->ft_force_adr, *st = d->sensordata + a->ft_torque_adr;
  double rf[3], rt[3];
  for (int i = 0; i < 3; i++) {
    rf[i] = R[3 * i] * sf[0] + R[3 * i + 1] * sf[1] + R[3 * i + 2] * sf[2];
    rt[i] = R[3 * i] * st[0] + R[3 * i + 1] * st[1] + R[3 * i + 2] * st[2];
  }
  double mass = a->calib_mass, wt[3], c[3], lever[3];
  for (int i = 0; i < 3; i++) wt[i] = mass * a->gravity[i]; /* weight [N] */
  const double *X = d->xmat + 9 * a->ft_body, *cl = a->calib_com;
  for (int i = 0; i < 3; i++) c[i] = X[3 * i] * cl[0] + X[3 * i + 1] * cl[1] + X[3 * i + 2] * cl[2];
  for (int i = 0; i < 3; i++) lever[i] = c[i] + d->xpos[3 * a->ft_body + i] - d->site_xpos[3 * a->ft_site + i];
  w[0] = -rf[0] - wt[0];
  w[1] = -rf[1] - wt[1];
  w[2] = -rf[2] - wt[2];
  w[3] = -rt[0] - (lever[1] * wt[2] - lever[2] * wt[1]);
  w[4] = -rt[1] - (lever[2] * wt[0] - lever[0] * wt[2]);
  w[5] = -rt[2] - (lever[0] * wt[1] - lever[1] * wt[0]);
}

void ts_lowpass(double y[6], const double x[6], double alpha, int64_t *primed) {
  if (!*primed) {
    memcpy(y, x, 6 * sizeof(double));
    *primed = 1;
    return;
  }
  for (int k = 0; k < 6; k++) y[k] += alpha * (x[k] - y[k]);
}

#define FULL_SCALE_G 2.0

double ts_accel_read(double phi, double g, double bias, double noise_std, double z) {
  double a = g * sin(phi) + bias, fs = FULL_SCALE_G * g;
  if (noise_std > 0.0) a += noise_std * z;
  return fmin(fmax(a, -fs), fs);
}

double ts_accel_swivel(double a, double g) { return asin(fmin(fmax(a / g, -1.0), 1.0)); }

static void cap3(double v[3], double limit, int *capped) {
  double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  *capped = 0;
  if (n <= limit) return;
  double f = limit / n;
  for (int k = 0; k < 3; k++) v[k] *= f;
  *capped = 1;
}

void ts_operator_advance(ts_session *s) {
  if (s->op_scripted) return;
  double dt = s->op_dt, wn = s->op_omega, k = wn * wn, c = 2.0 * wn;
  double v[3], step[3], err[3], w[3], turn[3], RgRt[9], E[9], R[9];
  int capped;
  for (int i = 0; i < 3; i++) v[i] = s->op_v[i] + (k * (s->op_goal_p[i] - s->op_p[i]) - c * s->op_v[i]) * dt;
  for (int i = 0; i < 3; i++) step[i] = v[i] * dt;
  cap3(step, s->op_max_speed * dt, &capped);
  if (capped)
    for (int i = 0; i < 3; i++) v[i] = step[i] / dt;
  for (int i = 0; i < 3; i++) {
    s->op_v[i] = v[i];
    s->op_p[i] = s->op_p[i] + step[i];
  }
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double t = 0.0;
      for (int m = 0; m < 3; m++) t += s->op_goal_R[3 * i + m] * s->op_R[3 * j + m];
      RgRt[3 * i + j] = t;
    }
  ts_log3(RgRt, err);
  for (int i = 0; i < 3; i++) w[i] = s->op_w[i] + (k * err[i] - c * s->op_w[i]) * dt;
  for (int i = 0; i < 3; i++) turn[i] = w[i] * dt;
  cap3(turn, s->op_max_rate * dt, &capped);
  if (capped)
    for (int i = 0; i < 3; i++) w[i] = turn[i] / dt;
  for (int i = 0; i < 3; i++) {
    s->op_w[i] = w[i];
    turn[i] = w[i] * dt;
  }
  ts_exp3(turn, E);
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double t = 0.0;
      for (int m = 0; m < 3; m++) t += E[3 * i + m] * s->op_R[3 * m + j];
      R[3 * i + j] = t;
    }
  memcpy(s->op_R, R, sizeof R);
  double sa = k * (s->op_goal_swivel - s->op_swivel) - c * s->op_swivel_rate;
  s->op_swivel_rate += sa * dt;
  s->op_swivel += s->op_swivel_rate * dt;
}

void ts_operator_apply(ts_session *s) {
  ts_arm *a = &s->arm[0];
  mjData *d = a->pd;
  if (!s->op_engaged) {
    memset(s->op_wrench, 0, sizeof s->op_wrench);
  } else {
    double *vel = s->op_vel, RRt[9], e[3];
    mj_objectVelocity(a->pm, d, mjOBJ_SITE, (int)a->wrist_site, vel, 0); /* (angular, linear) */
    const double *p = d->site_xpos + 3 * a->wrist_site, *Rs = d->site_xmat + 9 * a->wrist_site;
    for (int i = 0; i < 3; i++)
      for (int j = 0; j < 3; j++) {
        double t = 0.0;
        for (int m = 0; m < 3; m++) t += s->op_R[3 * i + m] * Rs[3 * j + m];
        RRt[3 * i + j] = t;
      }
    ts_log3(RRt, e);
    for (int i = 0; i < 3; i++) {
      s->op_wrench[i] = s->op_K * (s->op_p[i] - p[i]) + s->op_B * (s->op_v[i] - vel[3 + i]);
      s->op_wrench[3 + i] = s->op_Kr * e[i] + s->op_Br * (s->op_w[i] - vel[i]);
    }
  }
  memcpy(d->xfrc_applied + 6 * a->ft_body, s->op_wrench, 6 * sizeof(double));
}

void ts_safety_shape(ts_arm *a, const double *tau_in, double *tau_out) {
  int saturated = 0;
  for (int64_t i = 0; i < a->nv; i++) {
    double qi = a->q[i], vi = a->qd[i], ti = tau_in[i], tmax = a->tau_max[i];
    /* the watchdog looks at the law's own command */
    a->pinned[i] = (ti >= tmax || ti <= -tmax) ? a->pinned[i] + 1 : 0;
    if (qi < a->s_lo[i])
      ti += -a->s_k[i] * (qi - a->s_lo[i]) - a->s_d[i] * fmin(vi, 0.0);
    else if (qi > a->s_hi[i])
      ti -= a->s_k[i] * (qi - a->s_hi[i]) + a->s_d[i] * fmax(vi, 0.0);
    if (vi > a->s_vmax[i])
      ti -= a->s_dv[i] * (vi - a->s_vmax[i]);
    else if (vi < -a->s_vmax[i])
      ti -= a->s_dv[i] * (vi + a->s_vmax[i]);
    if (ti >= tmax)
      ti = tmax, saturated = 1;
    else if (ti <= -tmax)
      ti = -tmax, saturated = 1;
    tau_out[i] = ti;
  }
  a->saturated = saturated;
}

int64_t ts_safety_check(ts_arm *a, double dt, double saturation_time, double energy_limit, int64_t *joint,
                        double *value) {
  int64_t worst = 0;
  for (int64_t i = 1; i < a->nv; i++)
    if (a->pinned[i] > a->pinned[worst]) worst = i;
  if ((double)a->pinned[worst] * dt > saturation_time) {
    *joint = worst;
    *value = a->tau_max[worst];
    return TS_TRIP_PINNED;
  }
  a->s_tick++;
  if (a->s_tick % 10) return 0; /* the energy needs M(q): every 10 ms is enough */
  double M[TS_NV * TS_NV], Mq[TS_NV], e = 0.0;
  ts_arm_mass(a, a->q, M);
  for (int64_t j = 0; j < a->nv; j++) {
    double t = 0.0;
    for (int64_t i = 0; i < a->nv; i++) t += a->qd[i] * M[i * a->nv + j];
    Mq[j] = t;
  }
  for (int64_t j = 0; j < a->nv; j++) e += Mq[j] * a->qd[j];
  e = 0.5 * e;
  if (e > energy_limit) {
    *joint = -1;
    *value = e;
    return TS_TRIP_ENERGY;
  }
  return 0;
}

#if __has_include("ts_swivel.h")
#include "ts_swivel.h"
int ts_has_swivel(void) { return 1; }
#else
/* The swivel IK kernel (ts_swivel.c) is not in this build: the telesar scenario then runs
 * on the Python engine (telesar.engine.compiled checks ts_has_swivel). */
int ts_has_swivel(void) { return 0; }
int ts_swivel_ik(const ts_swivel_geom *g, const double P[3], const double R[9], double phi,
                 const double *q_ref, double q[7], double E[3]) {
  (void)g, (void)P, (void)R, (void)phi, (void)q_ref, (void)q, (void)E;
  return -1;
}
#endif
