/* The operator's goal filter and hand impedance; see ts_operator.h. A port of
 * telesar/sim/operator.py: Python floats there (plain IEEE here), numpy's 3x3 products and
 * pinocchio's log3 / exp3 through ts_numeric.h and ts_rotation.h. */
#include "ts_operator.h"

#include <math.h>
#include <string.h>

#include "ts_numeric.h"
#include "ts_rotation.h"

void ts_operator_params_init(ts_operator_params *p, double K, double B, double K_rot,
                             double B_rot, double smoothing_hz, double dt) {
    p->K = K;
    p->B = B;
    p->K_rot = K_rot;
    p->B_rot = B_rot;
    p->omega = 2.0 * TS_PI * smoothing_hz;
    p->dt = dt;
    p->max_speed = TS_MAX_TARGET_SPEED;
}

/* operator._cap: scale a 3-vector step down to at most `limit` in norm; 1 if it was. */
static int cap(double step[3], double limit) {
    double n = sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2]);
    if (n <= limit) return 0;
    double f = limit / n;
    for (int i = 0; i < 3; i++) step[i] *= f;
    return 1;
}

void ts_operator_advance(ts_operator_state *s, const ts_operator_params *p) {
    if (s->scripted) return;
    double dt = p->dt, wn = p->omega;
    double k = wn * wn, c = 2.0 * wn;
    double v[3], step[3];
    for (int i = 0; i < 3; i++) {
        v[i] = s->v[i] + (k * (s->goal_p[i] - s->p[i]) - c * s->v[i]) * dt;
        step[i] = v[i] * dt;
    }
    if (cap(step, p->max_speed * dt))
        for (int i = 0; i < 3; i++) v[i] = step[i] / dt;
    for (int i = 0; i < 3; i++) {
        s->v[i] = v[i];
        s->p[i] = s->p[i] + step[i];
    }
    double D[9], err[3], w[3], turn[3];
    ts_matmul_bt(s->goal_R, s->R, D); /* np.dot(goal_R, R.T) */
    ts_log3(D, err);
    for (int i = 0; i < 3; i++) {
        w[i] = s->w[i] + (k * err[i] - c * s->w[i]) * dt;
        turn[i] = w[i] * dt;
    }
    if (cap(turn, TS_MAX_TARGET_RATE * dt))
        for (int i = 0; i < 3; i++) w[i] = turn[i] / dt;
    double wdt[3], E[9], Rn[9];
    for (int i = 0; i < 3; i++) {
        s->w[i] = w[i];
        wdt[i] = w[i] * dt;
    }
    ts_exp3(wdt, E);
    ts_matmul(E, s->R, Rn); /* np.dot(exp3(w dt), R) */
    memcpy(s->R, Rn, sizeof Rn);
    double sa = k * (s->goal_swivel - s->swivel) - c * s->swivel_rate;
    s->swivel_rate += sa * dt;
    s->swivel += s->swivel_rate * dt;
}

void ts_operator_wrench(const ts_operator_state *s, const ts_operator_params *p,
                        const double grip_xpos[3], const double grip_xmat[9],
                        const double grip_vel[6], double wrench[6]) {
    if (!s->engaged) {
        memset(wrench, 0, 6 * sizeof(double));
        return;
    }
    double D[9], e[3];
    ts_matmul_bt(s->R, grip_xmat, D); /* np.dot(R, R_grip.T) */
    ts_log3(D, e);
    for (int i = 0; i < 3; i++) {
        wrench[i] = p->K * (s->p[i] - grip_xpos[i]) + p->B * (s->v[i] - grip_vel[3 + i]);
        wrench[3 + i] = p->K_rot * e[i] + p->B_rot * (s->w[i] - grip_vel[i]);
    }
}
