/* Encoders, F/T tool compensation and the low-pass filter; see ts_sensors.h. A port of
 * telesar/sim/sensors.py and ArmBinding.external_wrench (telesar/sim/world.py). */
#include "ts_sensors.h"

#include <math.h>
#include <string.h>

#include "ts_numeric.h"

int ts_encoders_init(ts_encoder_params *p, int n, double counts_per_rev, const double *ratios) {
    if (n < 1 || n > TS_SENSORS_MAX_JOINTS) return -1;
    memset(p, 0, sizeof *p);
    p->n = n;
    for (int i = 0; i < n; i++) p->resolution[i] = 2.0 * TS_PI / (counts_per_rev * ratios[i]);
    return 0;
}

void ts_encoders_read(const ts_encoder_params *p, const double *q, double *q_out) {
    for (int i = 0; i < p->n; i++) {
        double res = p->resolution[i];
        q_out[i] = rint(q[i] / res) * res; /* the default rounding mode: half to even */
    }
}

double ts_lowpass_alpha(double cutoff_hz, double dt) {
    return cutoff_hz > 0.0 ? 1.0 - exp(-2.0 * TS_PI * cutoff_hz * dt) : 1.0;
}

void ts_lowpass_reset(ts_lowpass_state *s) { s->primed = 0; }

void ts_lowpass_step(ts_lowpass_state *s, const ts_lowpass_params *p, const double *x,
                     double *y_out) {
    if (!s->primed) {
        memcpy(s->y, x, (size_t)p->n * sizeof(double));
        s->primed = 1;
    } else {
        for (int i = 0; i < p->n; i++) s->y[i] += p->alpha * (x[i] - s->y[i]);
    }
    if (y_out) memcpy(y_out, s->y, (size_t)p->n * sizeof(double));
}

void ts_ft_external_wrench(const ts_ft_calibration *c, const double site_xmat[9],
                           const double force[3], const double torque[3],
                           const double body_xmat[9], const double body_xpos[3],
                           const double site_xpos[3], double wrench[6]) {
    double rf[3], rt[3], com[3];
    ts_matvec(site_xmat, force, rf); /* the reading in world axes (numpy's R.dot) */
    ts_matvec(site_xmat, torque, rt);
    double m = c->mass;
    double w0 = m * c->gravity[0], w1 = m * c->gravity[1], w2 = m * c->gravity[2]; /* [N] */
    ts_matvec(body_xmat, c->com_local, com);
    /* Lever arm from the sensor point to the body's CoM [m], world axes. */
    double a0 = com[0] + body_xpos[0] - site_xpos[0];
    double a1 = com[1] + body_xpos[1] - site_xpos[1];
    double a2 = com[2] + body_xpos[2] - site_xpos[2];
    wrench[0] = -rf[0] - w0;
    wrench[1] = -rf[1] - w1;
    wrench[2] = -rf[2] - w2;
    wrench[3] = -rt[0] - (a1 * w2 - a2 * w1);
    wrench[4] = -rt[1] - (a2 * w0 - a0 * w2);
    wrench[5] = -rt[2] - (a0 * w1 - a1 * w0);
}

void ts_wrist_ft_init(ts_wrist_ft_params *p, const ts_ft_calibration *c, const double noise[6],
                      double alpha) {
    memset(p, 0, sizeof *p);
    p->calibration = *c;
    memcpy(p->noise, noise, sizeof p->noise);
    p->filter.n = 6;
    p->filter.alpha = alpha;
}

void ts_wrist_ft_read(ts_wrist_ft_state *s, const ts_wrist_ft_params *p,
                      const double site_xmat[9], const double force[3], const double torque[3],
                      const double body_xmat[9], const double body_xpos[3],
                      const double site_xpos[3], const double *z, double out[6]) {
    double w[6];
    ts_ft_external_wrench(&p->calibration, site_xmat, force, torque, body_xmat, body_xpos,
                          site_xpos, w);
    memcpy(s->last_true, w, sizeof w);
    int noisy = 0;
    for (int i = 0; i < 6; i++) noisy |= p->noise[i] > 0.0;
    if (noisy)
        for (int i = 0; i < 6; i++) w[i] = w[i] + z[i] * p->noise[i];
    ts_lowpass_step(&s->filter, &p->filter, w, out);
}
