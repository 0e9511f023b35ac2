/* Sensor models: motor encoders, the wrist F/T sensor with tool compensation and its
 * first-order low-pass filter. A C11 port of telesar.sim.sensors (Encoders, LowPass, WristFT)
 * and telesar.sim.world.ArmBinding.external_wrench, operation for operation (ts_numeric.h).
 *
 * Noise is an input (standard-normal samples drawn by the caller), never drawn here. Wrenches
 * are (force [N], torque [N m]) in world axes about the sensor point. No globals, no
 * allocation.
 */
#ifndef TS_SENSORS_H
#define TS_SENSORS_H

#ifdef __cplusplus
extern "C" {
#endif

#define TS_SENSORS_MAX_JOINTS 8
#define TS_LOWPASS_MAX 8

/* Encoders: joint angles quantised to `resolution` [rad] (counts per motor revolution x gear
 * ratio per joint revolution); rates pass through exactly (pulse timing, modelled exact). */
typedef struct {
    int n;
    double resolution[TS_SENSORS_MAX_JOINTS]; /* [rad] per count */
} ts_encoder_params;

/* resolution_i = 2 pi / (counts_per_rev ratio_i), as Encoders.__init__. Returns 0, or -1 if n
 * is out of 1..TS_SENSORS_MAX_JOINTS. */
int ts_encoders_init(ts_encoder_params *p, int n, double counts_per_rev, const double *ratios);

/* Measured angles [rad]: rint(q / res) res (round half to even, as np.rint). q_out may alias q. */
void ts_encoders_read(const ts_encoder_params *p, const double *q, double *q_out);

/* First-order low-pass y += alpha (x - y); the first sample primes y = x. */
typedef struct {
    int n;       /* signal size */
    double alpha; /* 1 - exp(-2 pi fc dt), or 1 (no filtering) when fc <= 0 */
} ts_lowpass_params;

typedef struct {
    double y[TS_LOWPASS_MAX]; /* filtered signal */
    int primed;               /* 0 until the first sample */
} ts_lowpass_state;

/* alpha of a cutoff fc [Hz] at time step dt [s]. numpy's exp and the C library's may differ in
 * the last bit: pass LowPass.alpha from Python where bit equality matters. */
double ts_lowpass_alpha(double cutoff_hz, double dt);

void ts_lowpass_reset(ts_lowpass_state *s);

/* One filter step on x (n values); the filtered value goes to y_out (may be NULL). */
void ts_lowpass_step(ts_lowpass_state *s, const ts_lowpass_params *p, const double *x,
                     double *y_out);

/* Tool compensation: the body hanging on the sensor, removed from the reading. */
typedef struct {
    double mass;         /* [kg] */
    double com_local[3]; /* CoM in the body frame [m] */
    double gravity[3];   /* world gravity [m/s^2] */
} ts_ft_calibration;

/* ArmBinding.external_wrench: the wrench the outside applies to the arm through the body on
 * the sensor, static weight removed: -R reading - weight (torque about the sensor point),
 * world axes. Inputs are MuJoCo's: the sensor site's rotation site_xmat (row-major) and
 * position site_xpos [m], the force and torque sensor readings [N, N m] (site frame, the wrench
 * the arm applies to the body), the body's rotation body_xmat and origin body_xpos [m]. */
void ts_ft_external_wrench(const ts_ft_calibration *c, const double site_xmat[9],
                           const double force[3], const double torque[3],
                           const double body_xmat[9], const double body_xpos[3],
                           const double site_xpos[3], double wrench[6]);

/* The wrist F/T sensor (WristFT): external wrench + noise, through the low-pass. */
typedef struct {
    ts_ft_calibration calibration;
    double noise[6];            /* noise std: force [N] x3, torque [N m] x3 */
    ts_lowpass_params filter;   /* n = 6 */
} ts_wrist_ft_params;

typedef struct {
    ts_lowpass_state filter;
    double last_true[6]; /* the last noiseless wrench [N, N m] */
} ts_wrist_ft_state;

/* Fill p: calibration, noise std (6) and the filter's alpha (see ts_lowpass_alpha). */
void ts_wrist_ft_init(ts_wrist_ft_params *p, const ts_ft_calibration *c, const double noise[6],
                      double alpha);

/* WristFT.read: filtered wrench [N, N m] to out (6). z: 6 standard-normal samples, read only
 * when some noise std is > 0 (as the Python model draws them only then; may be NULL else). */
void ts_wrist_ft_read(ts_wrist_ft_state *s, const ts_wrist_ft_params *p,
                      const double site_xmat[9], const double force[3], const double torque[3],
                      const double body_xmat[9], const double body_xpos[3],
                      const double site_xpos[3], const double *z, double out[6]);

#ifdef __cplusplus
}
#endif

#endif /* TS_SENSORS_H */
