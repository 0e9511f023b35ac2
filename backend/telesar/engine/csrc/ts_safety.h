/* The safety layer between each controller and its motors, and the session's state guards:
 * a C11 port of telesar.sim.safety.SafetyLayer (shape, check) and of the pure-math parts of
 * Session._check_state / the non-finite torque check (telesar.sim.session).
 *
 * Per arm, on the commanded torques [N m]: virtual walls (a spring-damper from WALL_MARGIN
 * before each hard stop, reaching the motor limit at the stop), speed limits (damping on the
 * excess speed), saturation at the motor limits (Tables 3 and 5). Joint order is the
 * controller's. No globals, no allocation; at most TS_SAFETY_MAX_JOINTS joints.
 */
#ifndef TS_SAFETY_H
#define TS_SAFETY_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define TS_SAFETY_MAX_JOINTS 8

/* safety.py's constants. */
#define TS_WALL_MARGIN (5.0 * (3.141592653589793 / 180.0)) /* [rad], np.radians(5.0) */
#define TS_SPEED_SOFTNESS 0.5  /* [rad/s] excess speed at which the damping reaches tau max */
#define TS_SATURATION_TIME 1.0 /* [s] a joint may stay pinned at its limit */
#define TS_ENERGY_LIMIT 30.0   /* [J] kinetic energy of an arm running away */
#define TS_ENERGY_EVERY 10     /* the energy is checked every 10th call of ts_safety_check */

/* check() results. Python formats the same messages from (code, joint, value). */
enum {
    TS_SAFETY_OK = 0,
    TS_SAFETY_PINNED = 1, /* "<arm> <joint>: torque pinned at its <value> N m limit for > 1 s" */
    TS_SAFETY_ENERGY = 2  /* "<arm>: kinetic energy <value> J > 30 J" */
};

/* Per-joint constants (SafetyLayer._prepare), all arrays of n. */
typedef struct {
    int n;                                  /* joints */
    double dt;                              /* tick [s] */
    double lo[TS_SAFETY_MAX_JOINTS];        /* lower wall start q_min + margin [rad] (-inf: none) */
    double hi[TS_SAFETY_MAX_JOINTS];        /* upper wall start q_max - margin [rad] (+inf: none) */
    double speed[TS_SAFETY_MAX_JOINTS];     /* speed limit [rad/s] */
    double tau[TS_SAFETY_MAX_JOINTS];       /* motor torque limit [N m] */
    double k_wall[TS_SAFETY_MAX_JOINTS];    /* wall stiffness tau / margin [N m/rad] */
    double d_wall[TS_SAFETY_MAX_JOINTS];    /* wall damping [N m s/rad] */
    double d_speed[TS_SAFETY_MAX_JOINTS];   /* speed-limit damping tau / softness [N m s/rad] */
} ts_safety_params;

/* The watchdog state. */
typedef struct {
    int64_t pinned[TS_SAFETY_MAX_JOINTS]; /* consecutive ticks each joint's command was at/over tau */
    int64_t tick;                         /* calls of ts_safety_check since reset */
    int saturated;                        /* 1 if the last shape() saturated any joint */
} ts_safety_state;

/* Fill p from JointLimits (q_min, q_max [rad], +-inf for full-turn joints; speed [rad/s];
 * tau [N m]) and the diagonal of the mass matrix at home [kg m^2] as SafetyLayer.__init__
 * does: k = tau / margin, d = 2 sqrt(k M_ii), d_speed = tau / softness. Returns 0, or -1 if
 * n is out of 1..TS_SAFETY_MAX_JOINTS. */
int ts_safety_params_init(ts_safety_params *p, int n, double dt, const double *q_min,
                          const double *q_max, const double *speed, const double *tau,
                          const double *mass_diag);

void ts_safety_reset(ts_safety_state *s);

/* SafetyLayer.shape: tau_out [N m] from the law's tau_in at joint angles q [rad] and rates
 * qd [rad/s]; updates the pinned counters and s->saturated. tau_out may alias tau_in. */
void ts_safety_shape(ts_safety_state *s, const ts_safety_params *p, const double *q,
                     const double *qd, const double *tau_in, double *tau_out);

/* 1 if the next ts_safety_check will evaluate the kinetic energy (and so reads M). */
int ts_safety_energy_due(const ts_safety_state *s);

/* SafetyLayer.check: a reason to safe-stop. M is the n x n joint-space mass matrix at q,
 * row-major [kg m^2], read only when the energy is due (may be NULL otherwise). On
 * TS_SAFETY_PINNED *joint is the worst joint and *value its torque limit [N m]; on
 * TS_SAFETY_ENERGY *value is the energy [J] (joint -1). */
int ts_safety_check(ts_safety_state *s, const ts_safety_params *p, const double *qd,
                    const double *M, int *joint, double *value);

/* Kinetic energy 0.5 qd^T M qd [J] (numpy's `0.5 * (qd @ M @ qd)`). */
double ts_kinetic_energy(int n, const double *qd, const double *M);

/* Python 3.11's sum(a) over doubles (left to right from 0): finite iff every entry is (short
 * of an overflowing sum), the session's one-sum finiteness test. (Python 3.12+ sums floats
 * with compensation: other last bits, the same finiteness.) */
double ts_py_sum(int n, const double *a);

/* Session._check_state's test of one world: 1 if sum(qpos) + sum(qvel) is finite and the
 * bad-qacc warning count is 0, else 0 (the caller restores the last finite state). */
int ts_state_ok(int nq, const double *qpos, int nv, const double *qvel, int badqacc_warnings);

/* The runaway guard: 1 if max |qd| > limit [rad/s], with *joint the first fastest joint and
 * *top its speed; else 0. */
int ts_runaway(int n, const double *qd, double limit, int *joint, double *top);

#ifdef __cplusplus
}
#endif

#endif /* TS_SAFETY_H */
