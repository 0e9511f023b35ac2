/* The runner core: pacing at 1 kHz and stepping of a worker's sessions in C, without the
 * GIL, between the moments Python has to look at a session (telesar.sim.crunner). */
#ifndef TS_RUNNER_H
#define TS_RUNNER_H

#include <stdint.h>

#include "ts_engine.h"

#define TS_PACE_WINDOW 1000 /* ticks summarised by the lateness and cost rings (1 s) */
#define TS_PACE_LADDER 12   /* steps of the lateness ladder (telesar.sim.runner.LATE_LADDER_MS) */
#define TS_PACE_RTF 40      /* (time, ticks) samples of the real-time factor, 50 ms apart */
#define TS_RUNNER_SLOTS 256 /* sessions per worker */

/* One session's pacing state. Python owns the memory (a ctypes struct); C reads and
 * writes it with the slot's mutex held (the runner's pass) or Python does (service). */
typedef struct ts_pace {
  ts_session *s;      /* the compiled engine's state, or NULL: Python steps the ticks */
  int64_t live;       /* realtime, not paused, not removed: C paces it */
  int64_t python;     /* Python steps its released ticks (C sets `due` and `need`) */
  int64_t need;       /* C asks Python to service the slot (window ends, trip, ticks due) */
  int64_t low;        /* ticks left in a window at which C asks for the next one */
  int64_t due;        /* python mode: ticks released for Python to step */
  int64_t t0_ns, d;   /* anchor [ns, CLOCK_MONOTONIC] and ticks stepped since it */
  int64_t batch;      /* most ticks stepped per pass (bounded catch-up) */
  int64_t max_lag_ns; /* a backlog beyond this is dropped (counted as slipped) */
  int64_t ticks, overruns, slipped, count, stepping_ns;
  int64_t hist[TS_PACE_LADDER + 1]; /* ticks per bracket of the ladder */
  double late[TS_PACE_WINDOW], cost[TS_PACE_WINDOW]; /* [s] rings, `count` entries written */
  int64_t rtf_n;                                     /* samples written */
  double rtf_t[TS_PACE_RTF], rtf_k[TS_PACE_RTF];     /* ring: time [s], ticks */
} ts_pace;

typedef struct ts_runner ts_runner;

/* How soon [ns] the loop looks again at a session whose slot Python holds. */
#define TS_RETRY_NS 100000

ts_runner *ts_runner_new(const double *ladder_s, int64_t fake, int64_t shared);
void ts_runner_free(ts_runner *r);
/* Slot of a new pace (-1: full); remove waits for a pass stepping it. */
int64_t ts_runner_add(ts_runner *r, ts_pace *p);
void ts_runner_remove(ts_runner *r, int64_t slot);
/* Python's hold on a slot: C does not step it meanwhile (blocking, call without the GIL). */
void ts_runner_lock(ts_runner *r, int64_t slot);
void ts_runner_unlock(ts_runner *r, int64_t slot);
/* A reader's copy of a session between two of its ticks: n regions src[i] -> dst[i] of
 * bytes[i] each, with the slot held only for the copies (call without the GIL: no Python
 * runs while C is kept from the session). */
void ts_runner_copy(ts_runner *r, int64_t slot, int64_t n, void *const *src, void *const *dst, const int64_t *bytes);
/* One pass at `now_ns`: step every released tick (at most `batch` per session); returns
 * the next release [ns] of any live session (INT64_MAX: none). */
int64_t ts_runner_pass(ts_runner *r, int64_t now_ns);
/* The worker loop (passes, sleeping until the next release or a wake) until stop. */
void ts_runner_loop(ts_runner *r, int64_t idle_ns, int64_t saturated_ns, int64_t yield_ns);
void ts_runner_wake(ts_runner *r);
void ts_runner_stop(ts_runner *r);
void ts_runner_rearm(ts_runner *r); /* clear a stop before the loop starts again */
/* Wait up to timeout_ns for a slot that needs Python; returns the number of requests. */
int64_t ts_runner_wait_service(ts_runner *r, int64_t timeout_ns);
void ts_runner_post_service(ts_runner *r);
/* Book k ticks Python stepped, the call returning at end_ns, `cost` [s] per tick. */
void ts_pace_book(ts_runner *r, ts_pace *p, int64_t k, int64_t end_ns, double cost);
/* Time spent in passes [ns], and passes made. */
int64_t ts_runner_busy_ns(ts_runner *r);
int64_t ts_runner_passes(ts_runner *r);
int64_t ts_runner_yields(ts_runner *r);
int64_t ts_monotonic_ns(void);
/* Run up to n more ticks of the session's prepared window (ticks_todo, noise, delivery);
 * stops after a tick that tripped. Returns the ticks run. (ts_tick.c) */
int64_t ts_advance(ts_session *s, int64_t n);

#endif
