/* The runner core (see ts_runner.h and telesar.sim.crunner for the design).
 *
 * Pacing of a session anchored at t0 with d ticks stepped since: tick number d is released
 * at t0 + d*DT and due at t0 + (d+1)*DT; lateness = end of the stepping call - due time.
 * The same arithmetic as telesar.sim.runner.SessionRunner, in integer nanoseconds. */
#define _GNU_SOURCE
#include "ts_runner.h"

#include "ts_arena.h"

#include <errno.h>
#include <limits.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define DT_NS 1000000LL /* one tick, 1 ms */
#define RTF_EVERY_NS 50000000LL

struct ts_runner {
  pthread_mutex_t mu[TS_RUNNER_SLOTS]; /* one per slot: held while stepping / servicing it */
  ts_pace *slot[TS_RUNNER_SLOTS];
  int64_t nslots;
  pthread_mutex_t table; /* guards slot[] and nslots changes */
  double ladder[TS_PACE_LADDER];
  int64_t fake; /* a fake clock: a call's end time is the pass's `now` */
  /* wake-ups of the loop */
  pthread_mutex_t wake_mu;
  pthread_cond_t wake_cv;
  int64_t woken, stop;
  /* requests for Python's service */
  pthread_mutex_t svc_mu;
  pthread_cond_t svc_cv;
  int64_t svc;
  int64_t busy_ns, passes, yields;
};

int64_t ts_monotonic_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static struct timespec at(int64_t ns) {
  struct timespec ts = {(time_t)(ns / 1000000000LL), (long)(ns % 1000000000LL)};
  return ts;
}

/* In the shared region when `shared` (a worker process steps it: its locks are process-
 * shared and robust, ts_arena.h), else on the heap (the same locks: a worker thread). */
ts_runner *ts_runner_new(const double *ladder_s, int64_t fake, int64_t shared) {
  ts_runner *r = shared ? ts_arena_alloc(sizeof *r) : calloc(1, sizeof *r);
  if (!r) return NULL;
  for (int i = 0; i < TS_RUNNER_SLOTS; i++) ts_mutex_init(&r->mu[i]);
  ts_mutex_init(&r->table);
  ts_mutex_init(&r->wake_mu);
  ts_mutex_init(&r->svc_mu);
  ts_cond_init(&r->wake_cv);
  ts_cond_init(&r->svc_cv);
  memcpy(r->ladder, ladder_s, sizeof r->ladder);
  r->fake = fake;
  return r;
}

void ts_runner_free(ts_runner *r) {
  if (!r) return;
  if (ts_arena_contains(r)) {
    /* A worker process killed while it waited on a condition variable stays counted as
     * its waiter: pthread_cond_destroy would wait for it for ever. Nothing else holds
     * the region's block once the worker is gone: it is freed as it is. */
    ts_arena_free(r);
    return;
  }
  for (int i = 0; i < TS_RUNNER_SLOTS; i++) pthread_mutex_destroy(&r->mu[i]);
  pthread_mutex_destroy(&r->table);
  pthread_mutex_destroy(&r->wake_mu);
  pthread_mutex_destroy(&r->svc_mu);
  pthread_cond_destroy(&r->wake_cv);
  pthread_cond_destroy(&r->svc_cv);
  free(r);
}

int64_t ts_runner_add(ts_runner *r, ts_pace *p) {
  int64_t got = -1;
  ts_lock(&r->table);
  for (int64_t i = 0; i < TS_RUNNER_SLOTS; i++) {
    if (!r->slot[i]) {
      ts_lock(&r->mu[i]);
      r->slot[i] = p;
      pthread_mutex_unlock(&r->mu[i]);
      if (i >= r->nslots) r->nslots = i + 1;
      got = i;
      break;
    }
  }
  pthread_mutex_unlock(&r->table);
  return got;
}

void ts_runner_remove(ts_runner *r, int64_t slot) {
  if (slot < 0 || slot >= TS_RUNNER_SLOTS) return;
  ts_lock(&r->table);
  ts_lock(&r->mu[slot]);
  r->slot[slot] = NULL;
  pthread_mutex_unlock(&r->mu[slot]);
  while (r->nslots > 0 && !r->slot[r->nslots - 1]) r->nslots--;
  pthread_mutex_unlock(&r->table);
}

void ts_runner_lock(ts_runner *r, int64_t slot) { ts_lock(&r->mu[slot]); }
void ts_runner_unlock(ts_runner *r, int64_t slot) { pthread_mutex_unlock(&r->mu[slot]); }

void ts_runner_copy(ts_runner *r, int64_t slot, int64_t n, void *const *src, void *const *dst, const int64_t *bytes) {
  ts_lock(&r->mu[slot]);
  for (int64_t i = 0; i < n; i++) memcpy(dst[i], src[i], (size_t)bytes[i]);
  pthread_mutex_unlock(&r->mu[slot]);
}

void ts_runner_post_service(ts_runner *r) {
  ts_lock(&r->svc_mu);
  r->svc++;
  pthread_cond_signal(&r->svc_cv);
  pthread_mutex_unlock(&r->svc_mu);
}

int64_t ts_runner_wait_service(ts_runner *r, int64_t timeout_ns) {
  int64_t deadline = ts_monotonic_ns() + timeout_ns;
  struct timespec ts = at(deadline);
  ts_lock(&r->svc_mu);
  while (r->svc == 0 && !r->stop) {
    if (ts_cond_timedwait(&r->svc_cv, &r->svc_mu, &ts) == ETIMEDOUT) break;
  }
  int64_t n = r->svc;
  r->svc = 0;
  pthread_mutex_unlock(&r->svc_mu);
  return n;
}

void ts_pace_book(ts_runner *r, ts_pace *p, int64_t k, int64_t end_ns, double cost) {
  p->d += k;
  for (int64_t j = 0; j < k; j++) {
    int64_t due = p->t0_ns + (p->d - k + j + 1) * DT_NS;
    double late = (double)(end_ns - due) * 1e-9;
    int64_t i = p->count % TS_PACE_WINDOW;
    p->late[i] = late;
    p->cost[i] = cost;
    p->count++;
    int b = 0;
    while (b < TS_PACE_LADDER && r->ladder[b] < late) b++; /* bisect_left */
    p->hist[b]++;
    if (late > 0) p->overruns++;
  }
  p->ticks += k;
}

static void rtf_sample(ts_pace *p, int64_t now) {
  double t = (double)now * 1e-9;
  if (p->rtf_n > 0 && t - p->rtf_t[(p->rtf_n - 1) % TS_PACE_RTF] < RTF_EVERY_NS * 1e-9) return;
  p->rtf_t[p->rtf_n % TS_PACE_RTF] = t;
  p->rtf_k[p->rtf_n % TS_PACE_RTF] = (double)p->ticks;
  p->rtf_n++;
}

/* Released ticks of p at now (<= batch), dropping a backlog beyond max_lag; sets *next. */
static int64_t release(ts_pace *p, int64_t now, int64_t *next) {
  int64_t elapsed = now - p->t0_ns;
  int64_t released = (elapsed >= 0 ? elapsed / DT_NS : 0) + 1 - p->d;
  if (released * DT_NS > p->max_lag_ns) {
    int64_t drop = released - p->batch;
    p->slipped += drop;
    p->t0_ns += drop * DT_NS;
    released = p->batch;
  }
  int64_t due = released < 0 ? 0 : released > p->batch ? p->batch : released;
  rtf_sample(p, now);
  *next = p->t0_ns + (p->d + due) * DT_NS;
  return due;
}

int64_t ts_runner_pass(ts_runner *r, int64_t now) {
  int64_t start = r->fake ? now : ts_monotonic_ns(), next = INT64_MAX, ask = 0;
  int64_t n = r->nslots;
  for (int64_t i = 0; i < n; i++) {
    if (ts_trylock(&r->mu[i]) != 0) {
      /* Python holds it (a window lock, a reader's copy): look again soon. Not all of
       * its holders wake the loop when they let go, and this session's release may be
       * the only one: without this the loop would sleep the idle wait (200 ms). */
      if (next > now + TS_RETRY_NS) next = now + TS_RETRY_NS;
      continue;
    }
    ts_pace *p = r->slot[i];
    if (!p || !p->live) {
      pthread_mutex_unlock(&r->mu[i]);
      continue;
    }
    ts_session *s = p->python ? NULL : p->s;
    if (s ? (s->trip != TS_TRIP_NONE || s->ticks_done >= s->ticks_todo) : p->need) {
      if (s && !p->need) p->need = ask = 1; /* the window is used up: Python opens the next */
      pthread_mutex_unlock(&r->mu[i]);
      continue;
    }
    int64_t rel;
    int64_t due = release(p, now, &rel);
    if (rel < next) next = rel;
    if (due > 0 && !s) { /* Python steps it */
      p->due = due;
      p->need = ask = 1;
    } else if (due > 0) {
      /* Ticks of the window C has: it keeps stepping while Python prepares the next one. */
      int64_t t = r->fake ? now : ts_monotonic_ns();
      int64_t ran = ts_advance(s, due);
      int64_t end = r->fake ? now : ts_monotonic_ns();
      if (ran > 0) {
        ts_pace_book(r, p, ran, end, (double)(end - t) * 1e-9 / (double)ran);
        p->stepping_ns += end - t;
      }
      if (ran < due) next = now; /* ticks still released: come back once Python has */
      if (!p->need && (s->trip != TS_TRIP_NONE || s->ticks_todo - s->ticks_done <= p->low)) p->need = ask = 1;
    }
    pthread_mutex_unlock(&r->mu[i]);
  }
  if (ask) ts_runner_post_service(r);
  r->passes++;
  r->busy_ns += (r->fake ? now : ts_monotonic_ns()) - start;
  return next;
}

void ts_runner_wake(ts_runner *r) {
  ts_lock(&r->wake_mu);
  r->woken = 1;
  /* Once stopped, no loop waits here. A worker process killed in its wait stays counted
   * in the condition variable's group, and a signal that must switch groups would wait
   * for it for ever (glibc); the stop's broadcast does not switch. */
  if (!r->stop) pthread_cond_signal(&r->wake_cv);
  pthread_mutex_unlock(&r->wake_mu);
}

void ts_runner_rearm(ts_runner *r) {
  ts_lock(&r->wake_mu);
  r->stop = 0;
  pthread_mutex_unlock(&r->wake_mu);
}

void ts_runner_stop(ts_runner *r) {
  ts_lock(&r->wake_mu);
  r->stop = 1;
  pthread_cond_broadcast(&r->wake_cv);
  pthread_mutex_unlock(&r->wake_mu);
  ts_lock(&r->svc_mu);
  pthread_cond_broadcast(&r->svc_cv);
  pthread_mutex_unlock(&r->svc_mu);
}

static void sleep_until(ts_runner *r, int64_t deadline) {
  struct timespec ts = at(deadline);
  ts_lock(&r->wake_mu);
  while (!r->woken && !r->stop) {
    if (ts_cond_timedwait(&r->wake_cv, &r->wake_mu, &ts) == ETIMEDOUT) break;
  }
  r->woken = 0;
  pthread_mutex_unlock(&r->wake_mu);
}

void ts_runner_loop(ts_runner *r, int64_t idle_ns, int64_t saturated_ns, int64_t yield_ns) {
  int64_t awake_since = ts_monotonic_ns();
  while (1) {
    ts_lock(&r->wake_mu);
    int64_t stop = r->stop;
    r->woken = 0;
    pthread_mutex_unlock(&r->wake_mu);
    if (stop) break;
    int64_t now = ts_monotonic_ns();
    int64_t next = ts_runner_pass(r, now);
    now = ts_monotonic_ns();
    if (next > now) {
      sleep_until(r, next < now + idle_ns ? next : now + idle_ns);
      awake_since = ts_monotonic_ns();
    } else if (now - awake_since > saturated_ns) {
      /* never stepping without a sleep: a real-time thread would starve its core */
      r->yields++;
      struct timespec ts = at(yield_ns);
      nanosleep(&ts, NULL);
      awake_since = ts_monotonic_ns();
    }
  }
}

int64_t ts_runner_busy_ns(ts_runner *r) { return r->busy_ns; }
int64_t ts_runner_passes(ts_runner *r) { return r->passes; }
int64_t ts_runner_yields(ts_runner *r) { return r->yields; }
