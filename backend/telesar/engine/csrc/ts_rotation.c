/* Pinocchio's log3 / exp3 ported to C; see ts_rotation.h. Eigen's reductions as the wheel's
 * build evaluates them (found by comparing with pin.log3 bit for bit): a vectorised squared
 * norm of a contiguous 3-vector sums (x0^2 + x1^2) + x2^2, the strided trace is unrolled as a
 * tree, R00 + (R11 + R22); the cross product is the textbook formula. The rest follows
 * Pinocchio's expressions in order. Pinocchio evaluates both sides of each if_then_else and
 * keeps one; here only the kept side is computed (the same value: each is a pure function). */
#include "ts_rotation.h"

#include <float.h>
#include <math.h>

#include "ts_numeric.h"

#define EPS DBL_EPSILON

static double sqnorm3(const double a[3]) { return a[0] * a[0] + a[1] * a[1] + a[2] * a[2]; }

static void cross3(const double a[3], const double b[3], double out[3]) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* TaylorSeriesExpansion<double>::precision<degree>() = pow(eps, 1 / (degree + 1)), as the C
 * library computes it (Pinocchio evaluates it once at run time; the test suite checks these
 * literals against pow). */
#define PRECISION_2 0x1.965fea53d6e41p-18 /* pow(eps, 1/3) */
#define PRECISION_3 0x1.0000000000000p-13 /* pow(eps, 1/4) */

/* internal::compute_theta_axis<i0>, N column-major as Pinocchio sees it: N[c][r] = R(r, c). */
static void theta_axis(int i0, double val, double N[3][3], double *angle, double axis[3]) {
    int i1 = (i0 + 1) % 3, i2 = (i0 + 2) % 3;
#define RC(r, c) N[c][r]
    double s = sqrt(val + EPS + EPS * EPS) * (RC(i2, i1) >= RC(i1, i2) ? 1.0 : -1.0);
    axis[i0] = s / 2.0;
    axis[i1] = 1.0 / (2.0 * s) * (RC(i1, i0) + RC(i0, i1));
    axis[i2] = 1.0 / (2.0 * s) * (RC(i2, i0) + RC(i0, i2));
    double w = 1.0 / (2.0 * s) * (RC(i2, i1) - RC(i1, i2));
#undef RC
    double axis_norm = sqrt(sqnorm3(axis));
    *angle = 2.0 * atan2(axis_norm, w);
    for (int k = 0; k < 3; k++) axis[k] /= axis_norm;
}

void ts_log3(const double R[9], double w[3]) {
    /* renormalize_rotation_matrix, on columns: N[c] is column c. */
    double N[3][3];
    double c0[3] = {R[0], R[3], R[6]}, c1[3] = {R[1], R[4], R[7]};
    double n0 = sqrt(sqnorm3(c0)), n1 = sqrt(sqnorm3(c1));
    for (int r = 0; r < 3; r++) N[0][r] = c0[r] / n0, N[1][r] = c1[r] / n1;
    cross3(N[0], N[1], N[2]);
    cross3(N[1], N[2], N[0]);
#define RC(r, c) N[c][r]
    double tr = RC(0, 0) + (RC(1, 1) + RC(2, 2)); /* Eigen's unrolled diagonal().sum() */
    double cos_value = (tr - 1.0) / 2.0;
    double prec = PRECISION_2;

    /* Singular case theta = pi: the axis from the largest diagonal entry. */
    double val[3];
    for (int k = 0; k < 3; k++) val[k] = 2.0 * RC(k, k) - tr + 1.0;
    int pick = val[0] >= val[1] ? (val[0] >= val[2] ? 0 : 2) : (val[1] >= val[2] ? 1 : 2);

    double acos_expansion = sqrt(2.0 * (1.0 - cos_value) + EPS * EPS);
    double theta_nominal = tr <= 3.0 - prec
                               ? (tr >= -1.0 + prec ? acos(cos_value) : TS_PI - acos_expansion)
                               : acos_expansion;
    double a[3] = {0.5 * (RC(2, 1) - RC(1, 2)), 0.5 * (RC(0, 2) - RC(2, 0)),
                   0.5 * (RC(1, 0) - RC(0, 1))}; /* unSkew */
#undef RC
    double n2 = sqnorm3(a);
    double t = theta_nominal >= prec ? theta_nominal / sin(theta_nominal)
                                     : 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0;
    if (cos_value >= -1.0 + prec) {
        for (int k = 0; k < 3; k++) w[k] = t * a[k];
        return;
    }
    /* Pinocchio evaluates all three candidate axes and keeps one; only that one is needed. */
    double theta_singular, axis[3];
    theta_axis(pick, val[pick], N, &theta_singular, axis);
    for (int k = 0; k < 3; k++) w[k] = theta_singular * axis[k];
}

void ts_exp3(const double v[3], double R[9]) {
    double t2 = sqnorm3(v) + EPS * EPS;
    double t = sqrt(t2);
    double st = sin(t), ct = cos(t);
    double prec = PRECISION_3;
    int big = t > prec;
    double alpha_vxvx = big ? (1.0 - ct) / t2 : 0.5 - t2 / 24.0;
    double alpha_vx = big ? st / t : 1.0 - t2 / 6.0;
    for (int i = 0; i < 3; i++) {
        double u = alpha_vxvx * v[i];
        for (int j = 0; j < 3; j++) R[3 * i + j] = v[j] * u;
    }
    R[1] -= alpha_vx * v[2];
    R[3] += alpha_vx * v[2];
    R[2] += alpha_vx * v[1];
    R[6] -= alpha_vx * v[1];
    R[5] -= alpha_vx * v[0];
    R[7] += alpha_vx * v[0];
    ct = big ? ct : 1.0 - t2 / 2.0;
    R[0] += ct;
    R[4] += ct;
    R[8] += ct;
}
