/* The operator model: an intended hand pose and elbow swivel (the goal), a critically damped
 * 2nd-order filter that turns it into a smooth 1 kHz target, and the hand that holds the
 * master's grip through a spatial spring-damper (the hand impedance). A C11 port of
 * telesar.sim.operator.Operator.advance and the wrench of Operator.apply.
 *
 * Poses are in the operator's shoulder frame = the master world (x forward, y left, z up)
 * [m]; rotations 3x3 row-major; angular quantities are world-axis rotation vectors [rad].
 * Applying the wrench to the grip body (xfrc_applied) is the caller's job. No globals, no
 * allocation, no MuJoCo dependency: the grip's pose and velocity are inputs.
 */
#ifndef TS_OPERATOR_H
#define TS_OPERATOR_H

#ifdef __cplusplus
extern "C" {
#endif

/* operator.py's per-tick caps on the target: speed [m/s] and turn rate [rad/s]. */
#define TS_MAX_TARGET_SPEED 1.5
#define TS_MAX_TARGET_RATE 3.0

typedef struct {
    double K, B;         /* hand stiffness [N/m] and damping [N s/m] */
    double K_rot, B_rot; /* [N m/rad], [N m s/rad] */
    double omega;        /* natural frequency of the goal filter, 2 pi smoothing_hz [rad/s] */
    double dt;           /* tick [s] */
    double max_speed;    /* cap of the target's speed toward the goal [m/s], <= TS_MAX_TARGET_SPEED */
} ts_operator_params;

typedef struct {
    double goal_p[3], goal_R[9], goal_swivel; /* intended pose [m], rotation, swivel [rad] */
    double p[3], R[9];                        /* target pose */
    double v[3], w[3];                        /* target velocity [m/s], angular velocity [rad/s] */
    double swivel, swivel_rate;               /* target swivel [rad] and its rate [rad/s] */
    int scripted;                             /* 1: the target is driven directly (no filter) */
    int engaged;                              /* 1: the hand holds the grip */
} ts_operator_state;

/* Fill p: hand impedance and the filter's omega = 2 pi smoothing_hz (as Operator.__init__),
 * the speed cap at TS_MAX_TARGET_SPEED (a goal may lower it: Operator.max_speed). */
void ts_operator_params_init(ts_operator_params *p, double K, double B, double K_rot,
                             double B_rot, double smoothing_hz, double dt);

/* Operator.advance: one tick of the goal filter (nothing when scripted). The target's step is
 * capped at max_speed dt [m] and TS_MAX_TARGET_RATE dt [rad]. */
void ts_operator_advance(ts_operator_state *s, const ts_operator_params *p);

/* The hand wrench on the grip [N, N m], world axes, about the grip point (Operator.apply):
 * K (p - p_grip) + B (v - v_grip), K_rot log3(R R_grip^T) + B_rot (w - w_grip); zeros when
 * not engaged. grip_vel is mj_objectVelocity of the grip site in world orientation
 * (angular [rad/s], then linear [m/s]); grip_xpos [m] and grip_xmat are the site's pose. */
void ts_operator_wrench(const ts_operator_state *s, const ts_operator_params *p,
                        const double grip_xpos[3], const double grip_xmat[9],
                        const double grip_vel[6], double wrench[6]);

#ifdef __cplusplus
}
#endif

#endif /* TS_OPERATOR_H */
