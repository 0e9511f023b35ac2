/* The slave head's rate command and runaway check, as telesar/sim/head.py Head.command and
 * Head.check compute them (the same operations in the same order: both engines agree bit
 * for bit). The servo itself is MuJoCo's (intvelocity actuators in the MJCF). */
#include <math.h>

#include "ts_engine.h"
#include "ts_safety.h"

/* Python's min(a, b) / max(a, b): the first argument unless the second is smaller / larger. */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }

void ts_head_command(ts_session *s) {
  if (!s->has_head) return;
  mjData *d = s->wd[s->head_world];
  int halted = s->estopped || s->faulted;
  if (halted) {
    if (!s->head_holding) { /* the brake takes the set-point the stop came at */
      for (int i = 0; i < 2; i++) s->head_hold[i] = s->head_target[i] = d->act[s->head_actadr[i]];
      s->head_holding = 1;
    }
    s->head_velocity[0] = s->head_velocity[1] = 0.0;
  } else {
    s->head_holding = 0;
    double horizon = (double)(s->head_period > 1 ? s->head_period : 1) * s->dt;
    for (int i = 0; i < 2; i++) {
      double e = s->head_target[i] - d->act[s->head_actadr[i]];
      double v = s->head_velocity[i];
      /* As fast as allowed, slow enough to stop at the target, never past it here. */
      double want = copysign(
          py_min(py_min(s->head_speed, sqrt(2 * s->head_accel * fabs(e))), fabs(e) / horizon), e);
      double dv = s->head_accel * horizon;
      s->head_velocity[i] = py_max(v - dv, py_min(v + dv, want));
    }
  }
  for (int i = 0; i < 2; i++) d->ctrl[s->head_act[i]] = s->head_velocity[i];
}

void ts_head_check(ts_session *s) {
  if (!s->has_head) return;
  const mjData *d = s->wd[s->head_world];
  double qd[2] = {d->qvel[s->head_dof[0]], d->qvel[s->head_dof[1]]}, top;
  int j;
  if (ts_runaway(2, qd, s->head_runaway, &j, &top)) ts_trip(s, TS_TRIP_HEAD, -1, j, top);
}
