/* The tick's calls into the C kernels (ts_sensors, ts_swivel, ts_operator, ts_safety): each
 * adapter copies the engine's flat struct fields (ts_engine.h, mirrored by ctypes) into the
 * kernel's own parameter and state structs, calls it, and copies the state back. */
#ifndef TS_KERNELS_H
#define TS_KERNELS_H

#include "ts_engine.h"

/* Encoders: the plant's joint angles quantised into a->q, the rates into a->qd. */
void tk_encoders(ts_arm *a);
/* WristFT.read on the plant: a->ft_y filtered, a->ft_last_true; z: 6 normal draws or NULL. */
void tk_wrist_ft(ts_arm *a, const double *z);
/* The accelerometer reading at the operator's swivel and its swivel angle (eq 14). */
double tk_accel_swivel(const ts_session *s, double z);
/* swivel.solve_unchecked(P, R, phi, q_ref, check_limits=False): 0, nonzero if unreachable. */
int tk_swivel_ik(const ts_session *s, const double P[3], const double R[9], double phi, const double *q_ref,
                 double q[7], double E[3]);
void tk_operator_advance(ts_session *s);
/* The hand wrench on the master grip, applied to the grip body (Operator.apply). */
void tk_operator_apply(ts_session *s);
/* SafetyLayer.shape of the command tau_in at the measurement (a->q, a->qd). */
void tk_safety_shape(ts_arm *a, const double *tau_in, double *tau_out);
/* SafetyLayer.check: a TS_TRIP_* reason (joint, value) or 0. */
int64_t tk_safety_check(ts_arm *a, double dt, int64_t *joint, double *value);

#endif
