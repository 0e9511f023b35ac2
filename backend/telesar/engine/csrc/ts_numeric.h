/* Python's and numpy's floating-point arithmetic, reproduced in C11 (header only).
 *
 * The C kernels (ts_swivel, ts_safety, ts_sensors, ts_operator) are ports of Python reference
 * code that mixes three kinds of arithmetic; each has a helper here so that a port can follow
 * the reference operation by operation:
 *
 * - Python floats: IEEE double, left to right, no contraction (the kernels are compiled with
 *   -ffp-contract=off). `math.sin`, `cos`, `atan2`, `asin`, `sqrt` and `x ** 2` are the C
 *   library's, used directly. Two are not: `math.hypot` is CPython's own correctly rounded
 *   vector norm (ts_py_hypot) and `x % y` has Python's sign rule (ts_py_mod).
 * - Python's `max(a, b)` / `min(a, b)` keep the first argument on ties (and for -0.0 vs 0.0):
 *   ts_py_max / ts_py_min.
 * - numpy's small products go through OpenBLAS, whose x86-64 FMA kernels (Haswell, SkylakeX)
 *   accumulate with fused multiply-adds. Measured on numpy 2.4 / OpenBLAS 0.3.31: `x @ y`,
 *   `x.dot(y)`, `A.T @ x`, `A @ B`, `A @ B.T`, `A.T @ B` give s = a0 b0; s = fma(a1, b1, s);
 *   s = fma(a2, b2, s) per entry (ts_dot3), while `A @ x` / `A.dot(x)` with a C-ordered A give
 *   fma(a2, x2, fma(a0, x0, a1 x1)) per row (ts_rowdot3). On a CPU without FMA, OpenBLAS
 *   rounds each product instead and these differ from numpy in the last bit.
 *
 * Matrices are 3x3 row-major double[9] throughout.
 */
#ifndef TS_NUMERIC_H
#define TS_NUMERIC_H

#include <float.h>
#include <math.h>

#define TS_PI 3.141592653589793
#define TS_TWO_PI (2.0 * TS_PI)

/* Python's max(a, b): b only if b > a. */
static inline double ts_py_max(double a, double b) { return b > a ? b : a; }

/* Python's min(a, b): b only if b < a. */
static inline double ts_py_min(double a, double b) { return b < a ? b : a; }

/* Python's float modulo x % y: the remainder takes the sign of y (CPython float_rem). */
static inline double ts_py_mod(double x, double y) {
    double mod = fmod(x, y);
    if (mod != 0.0) {
        if ((y < 0.0) != (mod < 0.0)) mod += y;
    } else {
        mod = copysign(0.0, y);
    }
    return mod;
}

/* Angle [rad] wrapped to (-pi, pi], as `pi - (pi - a) % (2 pi)` in Python. */
static inline double ts_wrap(double a) { return TS_PI - ts_py_mod(TS_PI - a, TS_TWO_PI); }

/* Error-free transformations used by CPython's vector norm (mathmodule.c). */
typedef struct {
    double hi, lo;
} ts_dd;

static inline ts_dd ts_dd_fast_sum(double a, double b) { /* requires |a| >= |b| */
    double x = a + b;
    ts_dd r = {x, (a - x) + b};
    return r;
}

static inline ts_dd ts_dd_mul(double x, double y) { /* exact product x y = hi + lo */
    double z = x * y;
    ts_dd r = {z, fma(x, y, -z)};
    return r;
}

/* CPython's math.hypot(x, y) for finite x, y: power-of-two scaling, exact squares,
 * compensated summation and one differential correction of the square root. */
static inline double ts_py_hypot(double x, double y) {
    double v0 = fabs(x), v1 = fabs(y);
    double max = v0 > 0.0 ? v0 : 0.0;
    if (v1 > max) max = v1;
    if (isinf(max)) return max;
    if (isnan(v0) || isnan(v1)) return NAN;
    if (max == 0.0) return max;
    int max_e;
    frexp(max, &max_e);
    if (max_e < -1023) { /* ldexp(1, -max_e) would overflow: make subnormals normal first */
        return DBL_MIN * ts_py_hypot(v0 / DBL_MIN, v1 / DBL_MIN);
    }
    double scale = ldexp(1.0, -max_e);
    double csum = 1.0, frac1 = 0.0, frac2 = 0.0;
    double vs[2] = {v0 * scale, v1 * scale};
    for (int i = 0; i < 2; i++) {
        ts_dd pr = ts_dd_mul(vs[i], vs[i]);
        ts_dd sm = ts_dd_fast_sum(csum, pr.hi);
        csum = sm.hi;
        frac1 += pr.lo;
        frac2 += sm.lo;
    }
    double h = sqrt(csum - 1.0 + (frac1 + frac2));
    ts_dd pr = ts_dd_mul(-h, h);
    ts_dd sm = ts_dd_fast_sum(csum, pr.hi);
    csum = sm.hi;
    frac1 += pr.lo;
    frac2 += sm.lo;
    double d = csum - 1.0 + (frac1 + frac2);
    h += d / (2.0 * h);
    return h / scale;
}

/* numpy/OpenBLAS 3-term dot: a0 b0, then fused a1 b1, a2 b2 (strides sa, sb). */
static inline double ts_dot3s(const double *a, int sa, const double *b, int sb) {
    double s = a[0] * b[0];
    s = fma(a[sa], b[sb], s);
    return fma(a[2 * sa], b[2 * sb], s);
}

static inline double ts_dot3(const double a[3], const double b[3]) { return ts_dot3s(a, 1, b, 1); }

/* numpy's `A @ x` row with C-ordered A (OpenBLAS dgemv_t): fma(a2, x2, fma(a0, x0, a1 x1)). */
static inline double ts_rowdot3(const double a[3], const double x[3]) {
    return fma(a[2], x[2], fma(a[0], x[0], a[1] * x[1]));
}

/* out = A @ B (numpy 3x3 product); out must not alias A or B. */
static inline void ts_matmul(const double A[9], const double B[9], double out[9]) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) out[3 * i + j] = ts_dot3s(A + 3 * i, 1, B + j, 3);
}

/* out = A @ B.T (numpy); out must not alias A or B. */
static inline void ts_matmul_bt(const double A[9], const double B[9], double out[9]) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) out[3 * i + j] = ts_dot3s(A + 3 * i, 1, B + 3 * j, 1);
}

/* out = A.T @ B (numpy); out must not alias A or B. */
static inline void ts_matmul_at(const double A[9], const double B[9], double out[9]) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) out[3 * i + j] = ts_dot3s(A + i, 3, B + j, 3);
}

/* out = A @ x with C-ordered A (numpy matrix-vector); out must not alias x. */
static inline void ts_matvec(const double A[9], const double x[3], double out[3]) {
    for (int i = 0; i < 3; i++) out[i] = ts_rowdot3(A + 3 * i, x);
}

/* out = A.T @ x (numpy); out must not alias x. */
static inline void ts_matTvec(const double A[9], const double x[3], double out[3]) {
    for (int i = 0; i < 3; i++) out[i] = ts_dot3s(A + i, 3, x, 1);
}

#endif /* TS_NUMERIC_H */
