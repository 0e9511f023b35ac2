/* Rotation vectors: Pinocchio's log3 and exp3 (pinocchio 4.1, src/spatial/log.hxx and
 * explog.hxx) in C11, operation for operation, so that the C kernels compute the same
 * rotation errors as the Python code that calls `pin.log3` / `pin.exp3`.
 * Matrices are 3x3 row-major double[9]; angles [rad]. No globals, no allocation.
 */
#ifndef TS_ROTATION_H
#define TS_ROTATION_H

#ifdef __cplusplus
extern "C" {
#endif

/* Rotation vector w [rad] of R (pin.log3: R is first re-orthonormalised; angle in [0, pi]). */
void ts_log3(const double R[9], double w[3]);

/* Rotation matrix of the rotation vector w [rad] (pin.exp3). */
void ts_exp3(const double w[3], double R[9]);

#ifdef __cplusplus
}
#endif

#endif /* TS_ROTATION_H */
