/* Safety shaping, watchdogs and state guards; see ts_safety.h. A port of
 * telesar/sim/safety.py (scalar Python floats there, so plain IEEE arithmetic here) and of
 * the finiteness and runaway tests of telesar/sim/session.py. */
#include "ts_safety.h"

#include <math.h>
#include <string.h>

#include "ts_numeric.h"

int ts_safety_params_init(ts_safety_params *p, int n, double dt, const double *q_min,
                          const double *q_max, const double *speed, const double *tau,
                          const double *mass_diag) {
    if (n < 1 || n > TS_SAFETY_MAX_JOINTS) return -1;
    memset(p, 0, sizeof *p);
    p->n = n;
    p->dt = dt;
    for (int i = 0; i < n; i++) {
        p->lo[i] = q_min[i] + TS_WALL_MARGIN;
        p->hi[i] = q_max[i] - TS_WALL_MARGIN;
        p->speed[i] = speed[i];
        p->tau[i] = tau[i];
        p->k_wall[i] = tau[i] / TS_WALL_MARGIN;                    /* full torque at the stop */
        p->d_wall[i] = 2.0 * sqrt(p->k_wall[i] * mass_diag[i]);    /* critically damped at home */
        p->d_speed[i] = tau[i] / TS_SPEED_SOFTNESS;
    }
    return 0;
}

void ts_safety_reset(ts_safety_state *s) { memset(s, 0, sizeof *s); }

void ts_safety_shape(ts_safety_state *s, const ts_safety_params *p, const double *q,
                     const double *qd, const double *tau_in, double *tau_out) {
    int saturated = 0;
    for (int i = 0; i < p->n; i++) {
        double qi = q[i], vi = qd[i], ti = tau_in[i];
        double lo = p->lo[i], hi = p->hi[i], vmax = p->speed[i], tmax = p->tau[i];
        double k = p->k_wall[i], d = p->d_wall[i], dv = p->d_speed[i];
        /* The watchdog looks at the law's own command: pinned beyond the limit means the law
         * asks for what the motors cannot give (unreachable goal, instability). */
        s->pinned[i] = (ti >= tmax || ti <= -tmax) ? s->pinned[i] + 1 : 0;
        if (qi < lo) /* inside the lower virtual wall */
            ti += -k * (qi - lo) - d * ts_py_min(vi, 0.0);
        else if (qi > hi)
            ti -= k * (qi - hi) + d * ts_py_max(vi, 0.0);
        if (vi > vmax)
            ti -= dv * (vi - vmax);
        else if (vi < -vmax)
            ti -= dv * (vi + vmax);
        if (ti >= tmax)
            ti = tmax, saturated = 1;
        else if (ti <= -tmax)
            ti = -tmax, saturated = 1;
        tau_out[i] = ti;
    }
    s->saturated = saturated;
}

int ts_safety_energy_due(const ts_safety_state *s) { return (s->tick + 1) % TS_ENERGY_EVERY == 0; }

double ts_kinetic_energy(int n, const double *qd, const double *M) {
    /* (qd @ M) @ qd with numpy's fused accumulation (see ts_numeric.h). */
    double e = 0.0;
    for (int j = 0; j < n; j++) {
        double vj = qd[0] * M[j];
        for (int i = 1; i < n; i++) vj = fma(qd[i], M[i * n + j], vj);
        e = j == 0 ? vj * qd[0] : fma(vj, qd[j], e);
    }
    return 0.5 * e;
}

int ts_safety_check(ts_safety_state *s, const ts_safety_params *p, const double *qd,
                    const double *M, int *joint, double *value) {
    int worst = 0; /* np.argmax: the first of the largest */
    for (int i = 1; i < p->n; i++)
        if (s->pinned[i] > s->pinned[worst]) worst = i;
    if ((double)s->pinned[worst] * p->dt > TS_SATURATION_TIME) {
        *joint = worst;
        *value = p->tau[worst];
        return TS_SAFETY_PINNED;
    }
    s->tick += 1;
    if (s->tick % TS_ENERGY_EVERY) return TS_SAFETY_OK; /* the energy needs M(q): every 10 ms */
    double energy = ts_kinetic_energy(p->n, qd, M);
    if (energy > TS_ENERGY_LIMIT) {
        *joint = -1;
        *value = energy;
        return TS_SAFETY_ENERGY;
    }
    return TS_SAFETY_OK;
}

double ts_py_sum(int n, const double *a) {
    double s = 0.0;
    for (int i = 0; i < n; i++) s += a[i];
    return s;
}

int ts_state_ok(int nq, const double *qpos, int nv, const double *qvel, int badqacc_warnings) {
    return badqacc_warnings <= 0 && isfinite(ts_py_sum(nq, qpos) + ts_py_sum(nv, qvel));
}

int ts_runaway(int n, const double *qd, double limit, int *joint, double *top) {
    int j = 0;
    double t = fabs(qd[0]);
    for (int i = 1; i < n; i++) /* Python's max(): the first of the largest */
        if (fabs(qd[i]) > t) t = fabs(qd[i]), j = i;
    if (!(t > limit)) return 0;
    *joint = j;
    *top = t;
    return 1;
}
