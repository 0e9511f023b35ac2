/* The per-part kernels the tick calls on the engine's structs: F/T tool compensation and
 * low-pass, the elbow accelerometer, the swivel IK, the operator's target filter and hand
 * impedance, the safety layer. ts_kernels.c adapts them to the engine's structs. */
#ifndef TS_KERNELS_H
#define TS_KERNELS_H

#include "ts_engine.h"

/* The external wrench on the arm at its F/T sensor, tool weight removed, world axes. */
void ts_external_wrench(const ts_arm *a, double w[6]);
/* y += alpha (x - y); the first call after a reset sets y = x. */
void ts_lowpass(double y[6], const double x[6], double alpha, int64_t *primed);
/* Accelerometer reading [m/s^2] at swivel phi [rad] with the standard normal draw z. */
double ts_accel_read(double phi, double g, double bias, double noise_std, double z);
double ts_accel_swivel(double a, double g);
/* swivel.solve_unchecked(P, R, phi, q_ref, check_limits=False): 0, or nonzero if unreachable. */
int ts_swivel_ik(const ts_swivel_geom *g, const double P[3], const double R[9], double phi,
                 const double *q_ref, double q[7], double E[3]);
int ts_has_swivel(void);
void ts_operator_advance(ts_session *s);
void ts_operator_apply(ts_session *s);
/* Shape the command tau_in into tau_out (walls, speed limits, saturation). */
void ts_safety_shape(ts_arm *a, const double *tau_in, double *tau_out);
/* A TS_TRIP_* reason (joint, value) or 0. */
int64_t ts_safety_check(ts_arm *a, double dt, double saturation_time, double energy_limit, int64_t *joint,
                        double *value);

#endif
