/* Arm algebra on the controllers' nominal MuJoCo model, and rotation helpers.
 *
 * The quantities match telesar/arms/model.py (Pinocchio): the task site's pose, its
 * LOCAL_WORLD_ALIGNED Jacobian (linear part at the site point, world = shoulder axes),
 * Jdot*qdot (classical acceleration at qdd = 0), Newton-Euler with armature, gravity and
 * the joint-space inertia. Locked joints of a reduced model stay at the angles Python wrote
 * into the nominal MjData; only the controller's joints are written here.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "ts_engine.h"
#include "ts_snapshot.h"

/* Payload on (the dynamic model) or off (the nominal CAD model). */
static void set_payload(ts_arm *a, int on) {
  int64_t b = a->payload_body;
  if (b < 0) return;
  a->m->body_mass[b] = on ? a->payload_mass : 0.0;
  for (int k = 0; k < 3; k++) a->m->body_inertia[3 * b + k] = on ? a->payload_inertia[k] : 0.0;
}

/* Write (q, qd) into the nominal data and run the position (and velocity) stages. */
static void prepare(ts_arm *a, const double *q, const double *qd, int payload) {
  set_payload(a, payload);
  mjData *d = a->d;
  for (int64_t i = 0; i < a->nv; i++) {
    d->qpos[a->dof[i]] = q[i];
    d->qvel[a->dof[i]] = qd ? qd[i] : 0.0;
  }
  mj_kinematics(a->m, d);
  mj_comPos(a->m, d);
  mj_comVel(a->m, d);
  a->prepared = q == a->q && qd == a->qd && payload;
}

/* Newton-Euler torques with armature at the prepared state; qdd may be NULL (zero). */
static void rne(ts_arm *a, const double *qdd, double *tau) {
  mjData *d = a->d;
  double full[TS_NV];
  for (int64_t i = 0; i < a->nv; i++) d->qacc[a->dof[i]] = qdd ? qdd[i] : 0.0;
  mj_rne(a->m, d, 1, full);
  for (int64_t i = 0; i < a->nv; i++) {
    int64_t k = a->dof[i];
    tau[i] = full[k] + (qdd ? a->m->dof_armature[k] * qdd[i] : 0.0);
  }
}

void ts_arm_jacobian_full(ts_arm *a, double *Jfull) {
  double jacp[3 * TS_NV], jacr[3 * TS_NV];
  int64_t nvm = a->nvm, nv = a->nv;
  mj_jacSite(a->m, a->d, jacp, jacr, (int)a->site);
  for (int r = 0; r < 3; r++)
    for (int64_t i = 0; i < nv; i++) {
      Jfull[r * nv + i] = jacp[r * nvm + a->dof[i]];
      Jfull[(3 + r) * nv + i] = jacr[r * nvm + a->dof[i]];
    }
}

void ts_arm_jdot_qdot(ts_arm *a, const double *qd, double *jdq) {
  double jacp[3 * TS_NV], jacr[3 * TS_NV];
  int64_t nvm = a->nvm;
  mj_jacDot(a->m, a->d, jacp, jacr, a->d->site_xpos + 3 * a->site, (int)a->site_body);
  for (int r = 0; r < 3; r++) {
    double sp = 0.0, sr = 0.0;
    for (int64_t i = 0; i < a->nv; i++) {
      sp += jacp[r * nvm + a->dof[i]] * qd[i];
      sr += jacr[r * nvm + a->dof[i]] * qd[i];
    }
    jdq[r] = sp;
    jdq[3 + r] = sr;
  }
}

/* Gravity torques g(q) [N m] of the dynamic (payload) or nominal model. */
void ts_arm_gravity(ts_arm *a, const double *q, int payload, double *g) {
  prepare(a, q, NULL, payload);
  rne(a, NULL, g);
}

/* Joint-space inertia [kg m^2] (armature included), nv x nv row-major, of the dynamic
 * (payload) or nominal model. */
void ts_arm_mass(ts_arm *a, const double *q, int payload, double *M) {
  double full[TS_NV * TS_NV];
  set_payload(a, payload);
  a->prepared = 0;
  for (int64_t i = 0; i < a->nv; i++) a->d->qpos[a->dof[i]] = q[i];
  mj_kinematics(a->m, a->d);
  mj_comPos(a->m, a->d);
  mj_crb(a->m, a->d);
  mj_fullM(a->m, a->d, full);
  for (int64_t i = 0; i < a->nv; i++)
    for (int64_t j = 0; j < a->nv; j++) M[i * a->nv + j] = full[a->dof[i] * a->nvm + a->dof[j]];
}

/* The task state of the arm's measurement (a->q, a->qd): x, R, xd, J, jdq, Jfull. Leaves
 * the nominal data prepared at (q, qd) with the payload, ready for ts_arm_rnea. */
void ts_arm_task_state(ts_arm *a) {
  int64_t nv = a->nv;
  prepare(a, a->q, a->qd, 1);
  ts_arm_jacobian_full(a, a->Jfull);
  if (a->task_kind == TS_TASK_ARC) {
    int64_t j = a->arc_joint;
    a->x[0] = a->arc_gain * a->q[j];
    a->xd[0] = a->arc_gain * a->qd[j];
    a->J[0] = a->arc_gain;
    a->jdq[0] = 0.0;
    return;
  }
  const double *sp = a->d->site_xpos + 3 * a->site, *sR = a->d->site_xmat + 9 * a->site;
  for (int k = 0; k < 3; k++) a->x[k] = a->has_offset ? sp[k] + a->offset[k] : sp[k];
  memcpy(a->R, sR, 9 * sizeof(double));
  for (int r = 0; r < 6; r++) {
    double s = 0.0;
    for (int64_t i = 0; i < nv; i++) s += a->Jfull[r * nv + i] * a->qd[i];
    a->xd[r] = s;
  }
  ts_arm_jdot_qdot(a, a->qd, a->jdq);
  for (int r = 0; r < 6; r++)
    for (int64_t c = 0; c < a->nact; c++) a->J[r * a->nact + c] = a->Jfull[r * nv + a->active[c]];
}

/* RNEA(q, qd, qdd) [N m] at the state ts_arm_task_state prepared. */
void ts_arm_rnea(ts_arm *a, const double *qdd, double *tau) {
  if (!a->prepared) prepare(a, a->q, a->qd, 1); /* a gravity or mass call came in between */
  rne(a, qdd, tau);
}

void ts_arm_algebra(ts_arm *a, const double *q, const double *qd, const double *qdd, int64_t payload,
                    double *p, double *R, double *J, double *jdq, double *tau, double *g, double *M) {
  prepare(a, q, qd, (int)payload);
  a->prepared = 0;
  if (p) memcpy(p, a->d->site_xpos + 3 * a->site, 3 * sizeof(double));
  if (R) memcpy(R, a->d->site_xmat + 9 * a->site, 9 * sizeof(double));
  if (J) ts_arm_jacobian_full(a, J);
  if (jdq) ts_arm_jdot_qdot(a, qd, jdq);
  if (tau) rne(a, qdd, tau);
  if (g) ts_arm_gravity(a, q, (int)payload, g);
  if (M) ts_arm_mass(a, q, (int)payload, M);
}

int ts_abi(void) { return TS_ABI; }
int ts_header_version(void) { return mjVERSION_HEADER; }
int ts_library_version(void) { return mj_version(); }

int64_t ts_layout_check(int64_t which) {
  switch (which) {
    case 0: return (int64_t)sizeof(ts_arm);
    case 1: return (int64_t)sizeof(ts_ctrl);
    case 2: return (int64_t)sizeof(ts_session);
    case 3: return (int64_t)offsetof(ts_arm, tau);
    case 4: return (int64_t)offsetof(ts_session, ticks_done);
    case 5: return (int64_t)offsetof(ts_session, ring);
    case 6: return (int64_t)offsetof(ts_session, theta3);
    case 7: return (int64_t)sizeof(ts_swivel_geom);
    case 8: return (int64_t)offsetof(ts_arm, s_lo);
    case 9: return (int64_t)offsetof(ts_session, op_omega);
    case 10: return (int64_t)offsetof(ts_session, head_target);
    case 11: return (int64_t)sizeof(ts_snapspec);
    case 12: return (int64_t)offsetof(ts_snapspec, has_head);
    case 13: return (int64_t)SN_SIZE;
    case 14: return (int64_t)offsetof(ts_session, net_on); /* network model */
    /* passivity */
    case 40: return (int64_t)offsetof(ts_session, pa_tool);
    case 41: return (int64_t)TS_FRAME;
    default: return -1;
  }
}
