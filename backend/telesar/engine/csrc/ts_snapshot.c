/* A reader's snapshot of a C-stepped session (see ts_snapshot.h and
 * telesar.engine.compiled.LiveCopy). Session.build_snapshot computes the same values with
 * Pinocchio and numpy; tests hold the two equal (the copies bit for bit, the derived values
 * to rounding). */
#include "ts_snapshot.h"

#include <math.h>
#include <string.h>

#include "ts_rotation.h"

void ts_mat_to_quat(const double R[9], double q[4]) {
  double m00 = R[0], m01 = R[1], m02 = R[2], m10 = R[3], m11 = R[4], m12 = R[5];
  double m20 = R[6], m21 = R[7], m22 = R[8];
  double t = m00 + m11 + m22, s;
  if (t > 0.0) {
    s = 2.0 * sqrt(1.0 + t);
    q[0] = 0.25 * s, q[1] = (m21 - m12) / s, q[2] = (m02 - m20) / s, q[3] = (m10 - m01) / s;
  } else if (m00 > m11 && m00 > m22) {
    s = 2.0 * sqrt(1.0 + m00 - m11 - m22);
    q[0] = (m21 - m12) / s, q[1] = 0.25 * s, q[2] = (m01 + m10) / s, q[3] = (m02 + m20) / s;
  } else if (m11 > m22) {
    s = 2.0 * sqrt(1.0 + m11 - m00 - m22);
    q[0] = (m02 - m20) / s, q[1] = (m01 + m10) / s, q[2] = 0.25 * s, q[3] = (m12 + m21) / s;
  } else {
    s = 2.0 * sqrt(1.0 + m22 - m00 - m11);
    q[0] = (m10 - m01) / s, q[1] = (m02 + m20) / s, q[2] = (m12 + m21) / s, q[3] = 0.25 * s;
  }
  double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  double sign = q[0] / n >= 0.0 ? 1.0 : -1.0;
  for (int k = 0; k < 4; k++) q[k] = sign * (q[k] / n);
}

/* The wrist pose of arm a at plant angles q: the task site of its nominal model, by
 * mj_kinematics on scratch data (the controllers' model in the shoulder frame, as
 * ArmModel.wrist_arrays; locked joints stay at the angles the scratch data holds). */
static void wrist_pose(const ts_arm *a, mjData *d, const double *q, double *p, double *R) {
  for (int64_t i = 0; i < a->nv; i++) d->qpos[a->dof[i]] = q[i];
  mj_kinematics(a->m, d);
  memcpy(p, d->site_xpos + 3 * a->site, 3 * sizeof(double));
  memcpy(R, d->site_xmat + 9 * a->site, 9 * sizeof(double));
}

/* The task pose x (3, or 1 for the arc task) of arm a (control/task.py pose_of). */
static void task_x(const ts_arm *a, const double *q, const double *p, double *x) {
  if (a->task_kind == TS_TASK_ARC) {
    x[0] = a->arc_gain * q[a->arc_joint];
    return;
  }
  for (int k = 0; k < 3; k++) x[k] = a->has_offset ? p[k] + a->offset[k] : p[k];
}

void ts_snapshot_derive(const ts_snapspec *sp, double *out) {
  const ts_session *s = sp->shadow;
  memset(out, 0, SN_SIZE * sizeof(double));
  double x[2][3];
  for (int i = 0; i < 2; i++) {
    const ts_arm *a = &s->arm[i];
    double *o = out + SN_ARM + i * SN_ARM_STRIDE;
    int64_t w = sp->arm_world[i];
    for (int64_t j = 0; j < a->nv; j++) {
      o[SN_Q + j] = sp->qpos[w][a->qpos_adr[j]];
      o[SN_QD + j] = sp->qvel[w][a->dof_adr[j]];
      o[SN_TAU + j] = a->tau[j];
    }
    memcpy(o + SN_FT, a->ft_y, 6 * sizeof(double));
    if (i == 1)
      for (int k = 0; k < 6; k++) out[SN_FE + k] = -a->ft_y[k];
    wrist_pose(a, sp->fk[i], o + SN_Q, o + SN_P, o + SN_R);
    ts_mat_to_quat(o + SN_R, o + SN_WXYZ);
    task_x(a, o + SN_Q, o + SN_P, x[i]);
  }
  /* tracking error X_m - X_s in the master's task (Task.error) */
  const ts_arm *m = &s->arm[0];
  const double *om = out + SN_ARM, *os = out + SN_ARM + SN_ARM_STRIDE;
  if (m->task_kind == TS_TASK_ARC || s->arm[1].task_kind == TS_TASK_ARC) {
    int64_t nx = m->task_kind == TS_TASK_ARC ? 1 : 3;
    for (int64_t k = 0; k < nx; k++) out[SN_ERROR + k] = x[0][k] - x[1][k];
    out[SN_ERROR_DIM] = (double)nx;
  } else {
    double RRt[9];
    for (int k = 0; k < 3; k++) out[SN_ERROR + k] = x[0][k] - x[1][k];
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++) {
        double acc = 0.0;
        for (int k = 0; k < 3; k++) acc += om[SN_R + 3 * r + k] * os[SN_R + 3 * c + k];
        RRt[3 * r + c] = acc;
      }
    ts_log3(RRt, out + SN_ERROR + 3);
    out[SN_ERROR_DIM] = 6.0;
  }
  memcpy(out + SN_OP_P, s->op_p, 3 * sizeof(double));
  memcpy(out + SN_OP_R, s->op_R, 9 * sizeof(double));
  memcpy(out + SN_OP_V, s->op_v, 3 * sizeof(double));
  ts_mat_to_quat(s->op_R, out + SN_OP_WXYZ);
  out[SN_SWIVEL] = s->op_swivel;
  out[SN_THETA3] = s->theta3;
  out[SN_HAS_THETA3] = (double)s->has_theta3;
  memcpy(out + SN_OPERATOR_Q, s->operator_q, 7 * sizeof(double));
  out[SN_HAS_OPERATOR_Q] = (double)s->has_operator_q;
  out[SN_SATURATED] = (double)s->saturated;
  out[SN_ALIGNING] = (double)s->align_active;
  out[SN_TICK] = (double)s->tick;
  out[SN_TOTAL_TICKS] = (double)s->total_ticks;
  out[SN_TRIP] = (double)s->trip;
  out[SN_SCRIPT] = s->script != NULL ? 1.0 : 0.0;
  if (sp->has_head) {
    int64_t w = sp->head_world;
    for (int j = 0; j < 2; j++) {
      out[SN_HEAD_Q + j] = sp->qpos[w][sp->head_qpos[j]];
      out[SN_HEAD_QD + j] = sp->qvel[w][sp->head_dof[j]];
      out[SN_HEAD_SP + j] = sp->act[w][sp->head_act[j]];
      out[SN_HEAD_TAU + j] = sp->qfrc_actuator[w][sp->head_dof[j]];
      out[SN_HEAD_TARGET + j] = s->head_target[j];
    }
    out[SN_HEAD_HOLDING] = (double)s->head_holding;
    for (int e = 0; e < 2; e++) {
      double *o = out + (e == 0 ? SN_EYE_L : SN_EYE_R);
      int64_t c = sp->head_cam[e];
      memcpy(o, sp->cam_xpos[w] + 3 * c, 3 * sizeof(double));
      mju_mat2Quat(o + 3, sp->cam_xmat[w] + 9 * c);
    }
  }
}

void ts_snapshot_take(ts_runner *r, int64_t slot, int64_t n, void *const *src, void *const *dst,
                      const int64_t *bytes, const ts_snapspec *spec, double *out) {
  ts_runner_copy(r, slot, n, src, dst, bytes);
  ts_snapshot_derive(spec, out);
}
