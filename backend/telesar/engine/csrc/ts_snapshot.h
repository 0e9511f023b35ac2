/* A reader's snapshot of a session that a C runner steps (telesar.engine.compiled.LiveCopy):
 * the copy of ts_runner_copy, then what Session.build_snapshot derives from it (the wrists'
 * forward kinematics, quaternions, the tracking error, the head's readings), in one call
 * without the GIL; the runner's slot is held only for the memcpys. */
#ifndef TS_SNAPSHOT_H
#define TS_SNAPSHOT_H
#include <stdint.h>

#include "ts_engine.h"
#include "ts_runner.h"

/* Where the derived values go in `out` (doubles; telesar.engine.layout SN_*). Per arm
 * (base SN_ARM + i * SN_ARM_STRIDE, 0 master, 1 slave): q, qd, tau [nv], ft [6], wrist p [3],
 * R [9] (row-major), wxyz [4]. */
enum {
  SN_ARM = 0,
  SN_Q = 0, SN_QD = 8, SN_TAU = 16, SN_FT = 24, SN_P = 30, SN_R = 33, SN_WXYZ = 42,
  SN_ARM_STRIDE = 46,
  SN_OP_P = 92, SN_OP_R = 95, SN_OP_V = 104, SN_OP_WXYZ = 107, SN_SWIVEL = 111, SN_THETA3 = 112,
  SN_HAS_THETA3 = 113, SN_OPERATOR_Q = 114, SN_HAS_OPERATOR_Q = 121, SN_SATURATED = 122,
  SN_ALIGNING = 123, SN_TICK = 124, SN_TOTAL_TICKS = 125, SN_TRIP = 126, SN_SCRIPT = 127,
  SN_ERROR = 128, SN_ERROR_DIM = 134,
  /* the head: q, qd, set-points, tau [2 each], target [2], holding, eyes (p [3], wxyz [4]) */
  SN_HEAD_Q = 135, SN_HEAD_QD = 137, SN_HEAD_SP = 139, SN_HEAD_TAU = 141, SN_HEAD_TARGET = 143,
  SN_HEAD_HOLDING = 145, SN_EYE_L = 146, SN_EYE_R = 153,
  SN_FE = 160, /* F_e [6]: the slave's filtered F/T reading, negated (Snapshot.F_e) */
  SN_SIZE = 166
};

/* What the reader's copy holds and how to read it. */
typedef struct {
  const ts_session *shadow;        /* the copy of the session struct (dst[0]) */
  mjData *fk[2];                   /* per arm: scratch data of its nominal model (forward
                                    * kinematics: the model is only read, never the tick's data) */
  int64_t arm_world[2];            /* the plant world of each arm */
  const double *qpos[2], *qvel[2]; /* per world: the copied arrays */
  const double *act[2], *qfrc_actuator[2], *cam_xpos[2], *cam_xmat[2];
  int64_t has_head, head_world, head_qpos[2], head_dof[2], head_act[2], head_cam[2];
} ts_snapspec;

/* Copy (as ts_runner_copy) and derive into out[SN_SIZE]. */
void ts_snapshot_take(ts_runner *r, int64_t slot, int64_t n, void *const *src, void *const *dst,
                      const int64_t *bytes, const ts_snapspec *spec, double *out);

/* The derivation alone, from a copy already made (tests). */
void ts_snapshot_derive(const ts_snapspec *spec, double *out);

/* Unit quaternion (w, x, y, z), w >= 0, of a row-major rotation matrix: Shepperd's method
 * as telesar.arms.rotation.mat_to_quat. */
void ts_mat_to_quat(const double R[9], double q[4]);

#endif /* TS_SNAPSHOT_H */
