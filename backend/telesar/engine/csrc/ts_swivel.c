/* Swivel-angle IK (eqs 11-15) and the elbow accelerometer (eq 14); see ts_swivel.h.
 *
 * A port of telesar/kinematics/swivel.py and accelerometer.py. Where the Python code uses
 * numpy products (|P|, the forearm direction after J1 and J2, the ill-conditioned branches)
 * this code uses the ts_numeric.h helpers that round as numpy does; elsewhere it follows the
 * Python scalar expressions term by term, so that the angles agree to the last bit (the
 * straight-arm and |q6| = 90 deg configurations amplify any last-bit difference).
 */
#include "ts_swivel.h"

#include <math.h>
#include <string.h>

#include "ts_numeric.h"

/* Tolerances of swivel.py (same names without the module prefix). */
#define LATERAL_TOL 1e-9      /* below this sqrt(nx^2 + nz^2) eq 13 is undefined */
#define LIMIT_TOL 1e-9        /* [rad] a joint this close outside its range is inside */
#define REACH_TOL 1e-12       /* [m] the reach boundary itself is reachable */
#define DEGENERATE 1e-12      /* below this a direction component counts as zero */
#define ILL_CONDITIONED 1e-2  /* below this min(|sin q4|, |cos q6|) use the matrix code */
#define TIE 1e-9              /* branch distances closer than this: decide with matrices */

static void rot_x(double a, double M[9]) {
    double c = cos(a), s = sin(a);
    const double m[9] = {1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c};
    memcpy(M, m, sizeof m);
}

static void rot_y(double a, double M[9]) {
    double c = cos(a), s = sin(a);
    const double m[9] = {c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c};
    memcpy(M, m, sizeof m);
}

static void rot_z(double a, double M[9]) {
    double c = cos(a), s = sin(a);
    const double m[9] = {c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0};
    memcpy(M, m, sizeof m);
}

/* A = A @ B (numpy product), B a scratch rotation. */
static void mul_into(double A[9], const double B[9]) {
    double t[9];
    ts_matmul(A, B, t);
    memcpy(A, t, sizeof t);
}

double ts_swivel_distance(const ts_swivel_geometry *g, double q4) {
    double L1 = g->L1, L2 = g->L2;
    return sqrt(L1 * L1 + L2 * L2 + 2.0 * L1 * L2 * cos(q4));
}

void ts_swivel_geometry_init(ts_swivel_geometry *g, double L1, double L2, const double Q0[9],
                             const double q_min[7], const double q_max[7],
                             const double q_home[7]) {
    g->L1 = L1;
    g->L2 = L2;
    memcpy(g->Q0, Q0, sizeof g->Q0);
    memcpy(g->q_min, q_min, sizeof g->q_min);
    memcpy(g->q_max, q_max, sizeof g->q_max);
    memcpy(g->q_home, q_home, sizeof g->q_home);
    g->reach_min = ts_swivel_distance(g, q_max[3]);
    g->reach_max = ts_swivel_distance(g, q_min[3]);
}

void ts_swivel_forward(const ts_swivel_geometry *g, const double q[7], double P[3], double R[9],
                       double E[3]) {
    double A[9], B[9], R02[9], R04[9];
    rot_y(-q[0], A);
    rot_x(-q[1], B);
    ts_matmul(A, B, R02);
    memcpy(R04, R02, sizeof R04);
    rot_z(q[2], B);
    mul_into(R04, B);
    rot_y(-q[3], B);
    mul_into(R04, B);
    for (int i = 0; i < 3; i++) {
        E[i] = -g->L1 * R02[3 * i + 2];
        P[i] = E[i] - g->L2 * R04[3 * i + 2];
    }
    double W[9];
    memcpy(W, R04, sizeof W);
    rot_z(q[4], B);
    mul_into(W, B);
    rot_y(-q[5], B);
    mul_into(W, B);
    rot_x(q[6], B);
    mul_into(W, B);
    ts_matmul(W, g->Q0, R);
}

/* u (eq 13) and v = n x u for the unit direction n; 0 if undefined (n along +-y). */
static int swivel_frame(double nx, double ny, double nz, double u[3], double v[3]) {
    double h = ts_py_hypot(nx, nz);
    if (h < LATERAL_TOL) return 0;
    double u0 = nz / h, u2 = -nx / h;
    u[0] = u0;
    u[1] = 0.0;
    u[2] = u2;
    v[0] = ny * u2;
    v[1] = nz * u0 - nx * u2;
    v[2] = -ny * u0;
    return 1;
}

int ts_swivel_angle(const double P[3], const double E[3], double *phi) {
    double L3 = sqrt(ts_dot3(P, P)); /* np.linalg.norm */
    if (L3 == 0.0) return TS_SWIVEL_AT_ORIGIN;
    double u[3], v[3];
    if (!swivel_frame(P[0] / L3, P[1] / L3, P[2] / L3, u, v)) return TS_SWIVEL_LATERAL;
    double eu = ts_dot3(E, u), ev = ts_dot3(E, v);
    *phi = ts_py_hypot(eu, ev) < DEGENERATE ? 0.0 : ts_wrap(atan2(ev, eu));
    return TS_SWIVEL_OK;
}

/* swivel._branch: all seven angles of the shoulder branch (q1, q2), with forearm direction f
 * and RQ = R Q0^T; returns the conditioning min(|sin q4|, |cos q6|) as computed. */
static double branch_scalar(double q1, double q2, double q4, const double f[3],
                            const double RQ[9], double q3_ref, double out[7]) {
    double ca = cos(-q1), sa = sin(-q1);
    double cb = cos(-q2), sb = sin(-q2);
    /* R02 = Ry(-q1) Rx(-q2) */
    double a00 = ca, a01 = sa * sb, a02 = sa * cb;
    double a10 = 0.0, a11 = cb, a12 = -sb;
    double a20 = -sa, a21 = ca * sb, a22 = ca * cb;
    const double R02[9] = {a00, a01, a02, a10, a11, a12, a20, a21, a22};
    double fr[3];
    ts_matTvec(R02, f, fr); /* numpy's R02.T.dot(f) */
    double fx = fr[0], fy = fr[1];
    double hf = ts_py_hypot(fx, fy);
    double q3 = hf > DEGENERATE ? atan2(fy, fx) : q3_ref;
    double c3 = cos(q3), s3 = sin(q3);
    double c4 = cos(-q4), s4 = sin(-q4);
    /* R04 = R02 Rz(q3) Ry(-q4), columns 0..2 */
    double t00 = a00 * c3 + a01 * s3, t10 = a10 * c3 + a11 * s3, t20 = a20 * c3 + a21 * s3;
    double b01 = a01 * c3 - a00 * s3, b11 = a11 * c3 - a10 * s3, b21 = a21 * c3 - a20 * s3;
    double b00 = t00 * c4 - a02 * s4, b10 = t10 * c4 - a12 * s4, b20 = t20 * c4 - a22 * s4;
    double b02 = t00 * s4 + a02 * c4, b12 = t10 * s4 + a12 * c4, b22 = t20 * s4 + a22 * c4;
    double r00 = RQ[0], r01 = RQ[1], r02 = RQ[2], r10 = RQ[3], r11 = RQ[4], r12 = RQ[5];
    double r20 = RQ[6], r21 = RQ[7], r22 = RQ[8];
    /* W = R04^T R Q0^T = Rz(q5) Ry(-q6) Rx(q7) */
    double w00 = b00 * r00 + b10 * r10 + b20 * r20;
    double w10 = b01 * r00 + b11 * r10 + b21 * r20;
    double w20 = b02 * r00 + b12 * r10 + b22 * r20;
    double w21 = b02 * r01 + b12 * r11 + b22 * r21;
    double w22 = b02 * r02 + b12 * r12 + b22 * r22;
    double c6 = ts_py_hypot(w00, w10);
    out[0] = ts_wrap(q1);
    out[1] = ts_wrap(q2);
    out[2] = ts_wrap(q3);
    out[3] = q4;
    out[4] = ts_wrap(atan2(w10, w00));
    out[5] = atan2(w20, c6);
    out[6] = ts_wrap(atan2(w21, w22));
    return ts_py_min(hf, c6);
}

/* swivel._branch_array: the same with numpy matrix products (the reference arithmetic). */
static void branch_matrix(double q1, double q2, double q4, const double f[3],
                          const double RQ[9], double q3_ref, double out[7]) {
    double A[9], B[9], R02[9], R04[9], W[9], fr[3];
    rot_y(-q1, A);
    rot_x(-q2, B);
    ts_matmul(A, B, R02);
    ts_matTvec(R02, f, fr);
    double q3 = ts_py_hypot(fr[0], fr[1]) > DEGENERATE ? atan2(fr[1], fr[0]) : q3_ref;
    memcpy(R04, R02, sizeof R04);
    rot_z(q3, B);
    mul_into(R04, B);
    rot_y(-q4, B);
    mul_into(R04, B);
    ts_matmul_at(R04, RQ, W);
    out[0] = ts_wrap(q1);
    out[1] = ts_wrap(q2);
    out[2] = ts_wrap(q3);
    out[3] = q4;
    out[4] = ts_wrap(atan2(W[3], W[0]));
    out[5] = atan2(W[6], ts_py_hypot(W[0], W[3]));
    out[6] = ts_wrap(atan2(W[7], W[8]));
}

static int inside(const double q[7], const double lo[7], const double hi[7]) {
    for (int i = 0; i < 7; i++)
        if (q[i] < lo[i] - LIMIT_TOL || q[i] > hi[i] + LIMIT_TOL) return 0;
    return 1;
}

static double distance(const double q[7], const double ref[7]) {
    double total = 0.0;
    for (int i = 0; i < 7; i++) total += pow(fabs(ts_wrap(q[i] - ref[i])), 2.0); /* x ** 2 */
    return total;
}

/* The branches inside the ranges (or, unchecked, both if none is); their number. */
static int make_pool(double cand[2][7], const ts_swivel_geometry *g, int check_limits,
                     const double *pool[2]) {
    int n = 0;
    for (int b = 0; b < 2; b++)
        if (inside(cand[b], g->q_min, g->q_max)) pool[n++] = cand[b];
    if (n == 0 && !check_limits) {
        pool[0] = cand[0];
        pool[1] = cand[1];
        n = 2;
    }
    return n;
}

int ts_swivel_solve(const ts_swivel_geometry *g, const double P[3], const double R[9],
                    double phi, const double *q_ref, int check_limits, double q[7], double E[3],
                    double *candidates) {
    const double *ref = q_ref ? q_ref : g->q_home;
    double L1 = g->L1, L2 = g->L2;
    double Px = P[0], Py = P[1], Pz = P[2];
    double L3 = sqrt(ts_dot3(P, P)); /* as np.linalg.norm: the straight arm amplifies its bits */
    double r_min = check_limits ? g->reach_min : fabs(L1 - L2);
    double r_max = check_limits ? g->reach_max : L1 + L2;
    if (L3 - r_max > REACH_TOL) return TS_SWIVEL_TOO_FAR;
    if (r_min - L3 > REACH_TOL) return TS_SWIVEL_TOO_CLOSE;
    double nx = Px / L3, ny = Py / L3, nz = Pz / L3;
    double u[3], v[3];
    if (!swivel_frame(nx, ny, nz, u, v)) return TS_SWIVEL_LATERAL;

    /* Triangle shoulder-elbow-wrist; Heron's form keeps the sines exact near the straight arm. */
    double k = (L1 + L2 + L3) * (L1 + L2 - L3) * (L3 + L1 - L2) * (L3 - L1 + L2);
    double K = sqrt(ts_py_max(k, 0.0)); /* 4 x triangle area */
    double q4 = atan2(K / (2.0 * L1 * L2), (L3 * L3 - L1 * L1 - L2 * L2) / (2.0 * L1 * L2));
    double cs = (L1 * L1 + L3 * L3 - L2 * L2) / (2.0 * L3); /* eqs 11-12: c = L1 cos(alpha) n */
    double r = K / (2.0 * L3);                              /* eq 12: L1 sin(alpha) */
    double cp = cos(phi), sp = sin(phi);
    double Ex = cs * nx + r * (cp * u[0] + sp * v[0]); /* eq 15 */
    double Ey = cs * ny + r * (cp * u[1] + sp * v[1]);
    double Ez = cs * nz + r * (cp * u[2] + sp * v[2]);
    const double f[3] = {(Px - Ex) / L2, (Py - Ey) / L2, (Pz - Ez) / L2};

    /* Upper-arm direction d = E / L1 = (cos q2 sin q1, -sin q2, -cos q2 cos q1). */
    double dx = Ex / L1, dy = Ey / L1, dz = Ez / L1;
    double h = ts_py_hypot(dx, dz);
    double q2 = atan2(-dy, h);
    double q1 = h > DEGENERATE ? atan2(dx, -dz) : ref[0];
    /* RQ = R Q0^T as Python scalar sums (row i of R with row j of Q0). */
    const double *Q = g->Q0;
    double RQ[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            RQ[3 * i + j] = R[3 * i] * Q[3 * j] + R[3 * i + 1] * Q[3 * j + 1] +
                            R[3 * i + 2] * Q[3 * j + 2];
    double RQa[9]; /* numpy's R @ Q0.T, only where the matrix code runs */
    int have_RQa = 0;
    double q3_ref = ref[2];
    const double shoulders[2][2] = {{q1, q2}, {q1 + TS_PI, TS_PI - q2}};
    double cand[2][7];
    for (int b = 0; b < 2; b++) {
        double cond = branch_scalar(shoulders[b][0], shoulders[b][1], q4, f, RQ, q3_ref, cand[b]);
        if (cond < ILL_CONDITIONED) {
            if (!have_RQa) ts_matmul_bt(R, Q, RQa), have_RQa = 1;
            branch_matrix(shoulders[b][0], shoulders[b][1], q4, f, RQa, q3_ref, cand[b]);
        }
    }
    const double *pool[2];
    int n = make_pool(cand, g, check_limits, pool);
    double d0 = 0.0, d1 = 0.0;
    if (n == 2) d0 = distance(pool[0], ref), d1 = distance(pool[1], ref);
    if (n == 2 && fabs(d0 - d1) < TIE) { /* a near tie: decide it with the reference arithmetic */
        if (!have_RQa) ts_matmul_bt(R, Q, RQa), have_RQa = 1;
        for (int b = 0; b < 2; b++)
            branch_matrix(shoulders[b][0], shoulders[b][1], q4, f, RQa, q3_ref, cand[b]);
        n = make_pool(cand, g, check_limits, pool);
        if (n == 2) d0 = distance(pool[0], ref), d1 = distance(pool[1], ref);
    }
    if (n == 0) {
        if (candidates) memcpy(candidates, cand, sizeof cand);
        return TS_SWIVEL_LIMITS;
    }
    const double *best = (n == 2 && d1 < d0) ? pool[1] : pool[0]; /* min() keeps the first */
    memcpy(q, best, 7 * sizeof(double));
    E[0] = Ex;
    E[1] = Ey;
    E[2] = Ez;
    return TS_SWIVEL_OK;
}

double ts_accel_read(const ts_accelerometer *a, double phi_true, double z) {
    double r = a->g * sin(phi_true) + a->bias;
    if (a->noise_std > 0.0) r += a->noise_std * z;
    double fs = 2.0 * a->g; /* ADXL202E full scale, +-2 g */
    return ts_py_min(ts_py_max(r, -fs), fs);
}

double ts_accel_swivel(const ts_accelerometer *a, double reading) {
    return asin(ts_py_min(ts_py_max(reading / a->g, -1.0), 1.0));
}
