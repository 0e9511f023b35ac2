/* Swivel-angle inverse kinematics of the 7-DOF slave arm (Tadakuma et al. 2005, eqs 11-15)
 * and the elbow accelerometer (eq 14): a C11 port of telesar.kinematics.swivel and
 * telesar.kinematics.accelerometer, operation for operation (see ts_numeric.h).
 *
 * Frames: the shoulder centre at the origin, x forward, y left, z up [m]; at q = 0 the arm
 * hangs straight down. Chain:
 *     R_wrist = Ry(-q1) Rx(-q2) Rz(q3) Ry(-q4) Rz(q5) Ry(-q6) Rx(q7) Q0
 *     E       = L1 Ry(-q1) Rx(-q2) (0, 0, -1)
 *     P       = E + L2 Ry(-q1) Rx(-q2) Rz(q3) Ry(-q4) (0, 0, -1)
 * Swivel phi: rotation of the elbow about the shoulder-wrist line n, from u (eq 13) towards
 * v = n x u. Rotations are 3x3 row-major double[9]; angles are wrapped to (-pi, pi].
 *
 * Pure functions of their arguments: no globals, no allocation, thread-safe.
 */
#ifndef TS_SWIVEL_H
#define TS_SWIVEL_H

#ifdef __cplusplus
extern "C" {
#endif

/* Return codes. Python raises UnreachableError for every nonzero code. */
enum {
    TS_SWIVEL_OK = 0,
    TS_SWIVEL_TOO_FAR = 1,    /* |P| beyond the reach (J4's range, or L1 + L2 unchecked) */
    TS_SWIVEL_TOO_CLOSE = 2,  /* |P| inside the minimum reach */
    TS_SWIVEL_LATERAL = 3,    /* P along +-y: eq 13 undefined */
    TS_SWIVEL_LIMITS = 4,     /* no shoulder branch keeps every joint in its range */
    TS_SWIVEL_AT_ORIGIN = 5   /* swivel_angle: |P| = 0 */
};

/* What the IK needs of the arm (telesar.kinematics.swivel.ArmGeometry). */
typedef struct {
    double L1, L2;      /* shoulder-elbow, elbow-wrist lengths [m] */
    double Q0[9];       /* rotation of the task site in the last wrist body, row-major */
    double q_min[7];    /* joint ranges [rad] */
    double q_max[7];
    double q_home[7];   /* home keyframe [rad]: the default reference of the branch choice */
    double reach_min;   /* shoulder-wrist distance [m] at q4 = q_max[3] (ArmGeometry.reach) */
    double reach_max;   /* ... at q4 = q_min[3] */
} ts_swivel_geometry;

/* Fill g from its parts and compute the reach as ArmGeometry.distance does. Q0 row-major. */
void ts_swivel_geometry_init(ts_swivel_geometry *g, double L1, double L2, const double Q0[9],
                             const double q_min[7], const double q_max[7],
                             const double q_home[7]);

/* Shoulder-wrist distance [m] at elbow angle q4 [rad] (q4 = 0: arm straight). */
double ts_swivel_distance(const ts_swivel_geometry *g, double q4);

/* Forward kinematics at q [rad]: wrist centre P [m], task rotation R (row-major), elbow E [m]. */
void ts_swivel_forward(const ts_swivel_geometry *g, const double q[7], double P[3], double R[9],
                       double E[3]);

/* Swivel angle [rad] of elbow E [m] for wrist P [m], in (-pi, pi]; 0 when E is on the
 * shoulder-wrist line. Returns TS_SWIVEL_OK, TS_SWIVEL_AT_ORIGIN or TS_SWIVEL_LATERAL. */
int ts_swivel_angle(const double P[3], const double E[3], double *phi);

/* swivel.solve_unchecked: the joint angles q [rad] that put the wrist centre at P [m] with
 * task rotation R at swivel phi [rad], and the elbow position E [m]. Of the two shoulder
 * branches the one inside the ranges (or any, check_limits = 0) closest to q_ref (NULL: the
 * home keyframe) wins. Inputs must be finite. On TS_SWIVEL_LIMITS both branches' angles go to
 * `candidates` (14 doubles, may be NULL) so that the caller can name the violated ranges;
 * on any nonzero code q and E are left unchanged. */
int ts_swivel_solve(const ts_swivel_geometry *g, const double P[3], const double R[9],
                    double phi, const double *q_ref, int check_limits, double q[7], double E[3],
                    double *candidates);

/* The ADXL202E on the operator's upper arm: a = g sin(phi) + bias + noise, clipped to +-2 g. */
typedef struct {
    double noise_std; /* [m/s^2], >= 0 */
    double bias;      /* [m/s^2] */
    double g;         /* [m/s^2], > 0 */
} ts_accelerometer;

/* Reading [m/s^2] at swivel phi_true [rad]; z is the standard-normal sample (used only when
 * noise_std > 0, as the Python model draws one only then). */
double ts_accel_read(const ts_accelerometer *a, double phi_true, double z);

/* Swivel [rad] of a reading [m/s^2]: asin(a / g) (eq 14), in [-pi/2, pi/2]. */
double ts_accel_swivel(const ts_accelerometer *a, double reading);

#ifdef __cplusplus
}
#endif

#endif /* TS_SWIVEL_H */
