/* Memory that a worker process shares with the server (telesar.engine.arena).
 *
 * One MAP_SHARED anonymous region, mapped once before any worker process is forked: it
 * is at the same address in every process, so the pointers of a session's C state (its
 * struct, ring, telemetry, noise and delivery buffers, and the plant's and the nominal
 * arms' mjModel / mjData, which MuJoCo allocates through mju_user_malloc once
 * ts_arena_hook_mujoco ran) mean the same in the server and in its workers. The region is
 * reserved (MAP_NORESERVE): pages are backed only once written, and large blocks give
 * their pages back when freed (MADV_REMOVE).
 *
 * Blocks come in power-of-two size classes with a free list each; a process-shared robust
 * mutex guards the lists (a process that dies holding it leaves it consistent). */
#ifndef TS_ARENA_H
#define TS_ARENA_H
#include <pthread.h>
#include <stdint.h>

#include "ts_engine.h"

/* Map the region of `bytes` (once; later calls return 0 if it is mapped). Returns 0 or
 * -errno. */
int64_t ts_arena_open(int64_t bytes);
int64_t ts_arena_base(void);
int64_t ts_arena_size(void);
/* Bytes in live blocks (with their headers and class rounding) and the high-water mark of
 * the region. */
int64_t ts_arena_used(void);
int64_t ts_arena_top(void);
/* A block of `bytes` (64-byte aligned, zeroed), or NULL (no region, or full). */
void *ts_arena_alloc(int64_t bytes);
/* Free a block; NULL is ignored; a pointer outside the region goes to free() (memory
 * MuJoCo allocated before its allocator was hooked). */
void ts_arena_free(void *p);
int64_t ts_arena_contains(const void *p);
/* Route MuJoCo's allocations (mju_malloc / mju_free) to the region. Returns 0, or -1 if
 * no region is mapped or another allocator is already hooked. */
int64_t ts_arena_hook_mujoco(void);
/* 0 if every buffer the C tick of `s` touches is in the region, else a code naming the
 * first that is not (telesar.engine.arena.UNSHARED). */
int64_t ts_arena_session_shared(const ts_session *s);

/* Process-shared, robust mutexes and condition variables (the runner core's). A lock
 * whose holder died is made consistent and taken (the holder's sessions are faulted by
 * the server, telesar.engine.crunner). */
void ts_mutex_init(pthread_mutex_t *m);
void ts_cond_init(pthread_cond_t *cv);
void ts_lock(pthread_mutex_t *m);
int ts_trylock(pthread_mutex_t *m); /* 0: taken */
/* pthread_cond_timedwait on a robust mutex; returns its result (ETIMEDOUT or 0). */
int ts_cond_timedwait(pthread_cond_t *cv, pthread_mutex_t *m, const struct timespec *at);

/* Fork a worker process that runs ts_runner_loop(r, ...) until the runner is stopped,
 * then exits (no Python runs in it). It dies with the server (PR_SET_PDEATHSIG), closes
 * the server's file descriptors and ignores SIGINT (the server stops it). Returns its pid
 * or -errno. r must be in the region. (ts_worker.c) */
struct ts_runner;
int64_t ts_worker_spawn(struct ts_runner *r, int64_t idle_ns, int64_t saturated_ns, int64_t yield_ns);

#endif
