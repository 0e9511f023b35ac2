/* Adapters from the engine's structs to the C kernels; see ts_kernels.h. */
#include <string.h>

#include "ts_kernels.h"
#include "ts_operator.h"
#include "ts_safety.h"
#include "ts_sensors.h"
#include "ts_swivel.h"


void tk_encoders(ts_arm *a) {
  ts_encoder_params p = {.n = (int)a->nv};
  double raw[TS_NV];
  const mjData *d = a->pd;
  for (int64_t i = 0; i < a->nv; i++) {
    p.resolution[i] = a->enc_res[i];
    raw[i] = d->qpos[a->qpos_adr[i]];
    a->qd[i] = d->qvel[a->dof_adr[i]];
  }
  ts_encoders_read(&p, raw, a->q);
}

void tk_wrist_ft(ts_arm *a, const double *z) {
  ts_ft_calibration c = {.mass = a->calib_mass};
  memcpy(c.com_local, a->calib_com, sizeof c.com_local);
  memcpy(c.gravity, a->gravity, sizeof c.gravity);
  ts_wrist_ft_params p;
  ts_wrist_ft_init(&p, &c, a->ft_noise, a->ft_alpha);
  ts_wrist_ft_state st = {.filter = {.primed = (int)a->ft_primed}};
  memcpy(st.filter.y, a->ft_y, 6 * sizeof(double));
  const mjData *d = a->pd;
  ts_wrist_ft_read(&st, &p, d->site_xmat + 9 * a->ft_site, d->sensordata + a->ft_force_adr,
                   d->sensordata + a->ft_torque_adr, d->xmat + 9 * a->ft_body, d->xpos + 3 * a->ft_body,
                   d->site_xpos + 3 * a->ft_site, a->ft_noisy ? z : NULL, a->ft_y);
  a->ft_primed = st.filter.primed;
  memcpy(a->ft_last_true, st.last_true, sizeof st.last_true);
}

double tk_accel_swivel(const ts_session *s, double z) {
  ts_accelerometer acc = {.noise_std = s->acc_noise, .bias = s->acc_bias, .g = s->acc_g};
  return ts_accel_swivel(&acc, ts_accel_read(&acc, s->op_swivel, z));
}

int tk_swivel_ik(const ts_session *s, const double P[3], const double R[9], double phi, const double *q_ref,
                 double q[7], double E[3]) {
  const ts_swivel_geom *g = &s->swivel;
  ts_swivel_geometry geo;
  ts_swivel_geometry_init(&geo, g->L1, g->L2, g->Q0, g->q_min, g->q_max, g->q_home);
  return ts_swivel_solve(&geo, P, R, phi, q_ref, 0, q, E, NULL);
}

static ts_operator_params op_params(const ts_session *s) {
  ts_operator_params p = {.K = s->op_K, .B = s->op_B, .K_rot = s->op_Kr, .B_rot = s->op_Br};
  p.omega = s->op_omega; /* Operator.omega as Python computed it */
  p.dt = s->op_dt;
  p.max_speed = s->op_max_speed;
  return p;
}

static void op_state_in(const ts_session *s, ts_operator_state *o) {
  memcpy(o->goal_p, s->op_goal_p, sizeof o->goal_p);
  memcpy(o->goal_R, s->op_goal_R, sizeof o->goal_R);
  o->goal_swivel = s->op_goal_swivel;
  memcpy(o->p, s->op_p, sizeof o->p);
  memcpy(o->R, s->op_R, sizeof o->R);
  memcpy(o->v, s->op_v, sizeof o->v);
  memcpy(o->w, s->op_w, sizeof o->w);
  o->swivel = s->op_swivel;
  o->swivel_rate = s->op_swivel_rate;
  o->scripted = (int)s->op_scripted;
  o->engaged = (int)s->op_engaged;
}

void tk_operator_advance(ts_session *s) {
  if (s->op_scripted) return;
  ts_operator_params p = op_params(s);
  ts_operator_state o;
  op_state_in(s, &o);
  ts_operator_advance(&o, &p);
  memcpy(s->op_p, o.p, sizeof o.p);
  memcpy(s->op_R, o.R, sizeof o.R);
  memcpy(s->op_v, o.v, sizeof o.v);
  memcpy(s->op_w, o.w, sizeof o.w);
  s->op_swivel = o.swivel;
  s->op_swivel_rate = o.swivel_rate;
}

void tk_operator_apply(ts_session *s) {
  ts_arm *a = &s->arm[0];
  mjData *d = a->pd;
  ts_operator_params p = op_params(s);
  ts_operator_state o;
  op_state_in(s, &o);
  if (s->op_engaged) mj_objectVelocity(a->pm, d, mjOBJ_SITE, (int)a->wrist_site, s->op_vel, 0);
  ts_operator_wrench(&o, &p, d->site_xpos + 3 * a->wrist_site, d->site_xmat + 9 * a->wrist_site, s->op_vel,
                     s->op_wrench);
  memcpy(d->xfrc_applied + 6 * a->ft_body, s->op_wrench, 6 * sizeof(double));
}

static void safety_in(const ts_arm *a, double dt, ts_safety_params *p, ts_safety_state *st) {
  p->n = (int)a->nv;
  p->dt = dt;
  size_t n = (size_t)a->nv * sizeof(double);
  memcpy(p->lo, a->s_lo, n);
  memcpy(p->hi, a->s_hi, n);
  memcpy(p->speed, a->s_vmax, n);
  memcpy(p->tau, a->tau_max, n);
  memcpy(p->k_wall, a->s_k, n);
  memcpy(p->d_wall, a->s_d, n);
  memcpy(p->d_speed, a->s_dv, n);
  memcpy(st->pinned, a->pinned, (size_t)a->nv * sizeof(int64_t));
  st->tick = a->s_tick;
  st->saturated = (int)a->saturated;
}

static void safety_out(ts_arm *a, const ts_safety_state *st) {
  memcpy(a->pinned, st->pinned, (size_t)a->nv * sizeof(int64_t));
  a->s_tick = st->tick;
  a->saturated = st->saturated;
}

void tk_safety_shape(ts_arm *a, const double *tau_in, double *tau_out) {
  ts_safety_params p;
  ts_safety_state st;
  safety_in(a, 0.0, &p, &st);
  ts_safety_shape(&st, &p, a->q, a->qd, tau_in, tau_out);
  safety_out(a, &st);
}

int64_t tk_safety_check(ts_arm *a, double dt, int64_t *joint, double *value) {
  ts_safety_params p;
  ts_safety_state st;
  safety_in(a, dt, &p, &st);
  double M[TS_NV * TS_NV];
  const double *Mp = NULL;
  if (ts_safety_energy_due(&st)) {
    ts_arm_mass(a, a->q, 1, M);
    Mp = M;
  }
  int j = -1;
  int why = ts_safety_check(&st, &p, a->qd, Mp, &j, value);
  safety_out(a, &st);
  *joint = j;
  return why == TS_SAFETY_PINNED ? TS_TRIP_PINNED : why == TS_SAFETY_ENERGY ? TS_TRIP_ENERGY : 0;
}
