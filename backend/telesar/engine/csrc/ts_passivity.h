/* The passivity tools of a delayed master-slave loop in the C tick: energy meters, the
 * two-port time-domain passivity approach (TDPA) and wave variables, as
 * telesar/control/passivity.py `Passivity` computes them (its docstring defines the ports,
 * their signs and the energies). Forces [N, N m] and velocities [m/s, rad/s] are task
 * vectors in the arm's shoulder frame; energies [J]. State: the `pa_*` block of ts_session.
 */
#ifndef TS_PASSIVITY_H
#define TS_PASSIVITY_H

#include "ts_engine.h"

enum { TS_PA_NONE = 0, TS_PA_METER = 1, TS_PA_TDPA = 2, TS_PA_WAVE = 3 };

/* Passivity.outgoing: stamp the frames about to be sent (master's to the slave, slave's to
 * the master) with the sender's energy (TDPA) or wave variable (wave). */
void ts_pa_outgoing(ts_session *s, double *from_master, double *from_slave);

/* Passivity.incoming: decode the delivered frames in place (`engaged` 0: aligning or
 * stopped, the tool restarts when engaged again). */
void ts_pa_incoming(ts_session *s, double *to_master, double *to_slave, int engaged);

/* A position-position controller's port: f, the coupling force on arm `side` (0 master),
 * metered and (TDPA) limited in place. */
void ts_pa_port(ts_session *s, int side, const ts_arm *a, double *f);

/* Passivity.close_tick and the tick's energy telemetry row (Session._record_energy). */
void ts_pa_close_tick(ts_session *s);

#endif /* TS_PASSIVITY_H */
