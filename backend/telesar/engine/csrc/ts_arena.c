/* The shared region and its allocator (see ts_arena.h). */
#define _GNU_SOURCE
#include "ts_arena.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#define ALIGN 64            /* block header size, and the alignment of every block */
#define PAGE 4096
#define MIN_CLASS 6         /* 64 bytes */
#define CLASSES 48
#define GIVE_BACK (64 << 10) /* blocks of this size and up return their pages when freed */
#define MAGIC 0x7453415245UL /* "tSARE" */

typedef struct {
  pthread_mutex_t mu;
  int64_t top;            /* bytes of the region handed out (bump pointer) */
  int64_t used;           /* bytes in live blocks */
  int64_t head[CLASSES];  /* offset of the first free block of each class (0: none) */
} arena_header;

typedef struct {
  uint64_t magic;
  int64_t cls;
  int64_t next; /* free list link (offset) while free */
  char pad[ALIGN - 24];
} block_header;

static char *g_base;
static int64_t g_size;

void ts_mutex_init(pthread_mutex_t *m) {
  pthread_mutexattr_t a;
  pthread_mutexattr_init(&a);
  pthread_mutexattr_setpshared(&a, PTHREAD_PROCESS_SHARED);
  pthread_mutexattr_setrobust(&a, PTHREAD_MUTEX_ROBUST);
  pthread_mutex_init(m, &a);
  pthread_mutexattr_destroy(&a);
}

void ts_cond_init(pthread_cond_t *cv) {
  pthread_condattr_t a;
  pthread_condattr_init(&a);
  pthread_condattr_setpshared(&a, PTHREAD_PROCESS_SHARED);
  pthread_condattr_setclock(&a, CLOCK_MONOTONIC);
  pthread_cond_init(cv, &a);
  pthread_condattr_destroy(&a);
}

void ts_lock(pthread_mutex_t *m) {
  if (pthread_mutex_lock(m) == EOWNERDEAD) pthread_mutex_consistent(m);
}

int ts_trylock(pthread_mutex_t *m) {
  int e = pthread_mutex_trylock(m);
  if (e == EOWNERDEAD) {
    pthread_mutex_consistent(m);
    return 0;
  }
  return e;
}

int ts_cond_timedwait(pthread_cond_t *cv, pthread_mutex_t *m, const struct timespec *at) {
  int e = pthread_cond_timedwait(cv, m, at);
  if (e == EOWNERDEAD) {
    pthread_mutex_consistent(m);
    e = 0;
  }
  return e;
}

int64_t ts_arena_open(int64_t bytes) {
  if (g_base) return 0;
  if (bytes < (int64_t)(1 << 20)) return -EINVAL;
  bytes = (bytes + PAGE - 1) / PAGE * PAGE;
  void *p = mmap(NULL, (size_t)bytes, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
  if (p == MAP_FAILED) return -errno;
  arena_header *h = p;
  ts_mutex_init(&h->mu);
  h->top = (sizeof(arena_header) + PAGE - 1) / PAGE * PAGE;
  g_size = bytes;
  g_base = p;
  return 0;
}

int64_t ts_arena_base(void) { return (int64_t)(intptr_t)g_base; }
int64_t ts_arena_size(void) { return g_size; }
int64_t ts_arena_used(void) { return g_base ? ((arena_header *)g_base)->used : 0; }
int64_t ts_arena_top(void) { return g_base ? ((arena_header *)g_base)->top : 0; }

int64_t ts_arena_contains(const void *p) {
  return g_base && (const char *)p >= g_base && (const char *)p < g_base + g_size;
}

static int64_t class_of(int64_t total) {
  int64_t c = MIN_CLASS;
  while (c < CLASSES && ((int64_t)1 << c) < total) c++;
  return c;
}

void *ts_arena_alloc(int64_t bytes) {
  if (!g_base || bytes < 0) return NULL;
  int64_t c = class_of(bytes + ALIGN);
  if (c >= CLASSES) return NULL;
  int64_t size = (int64_t)1 << c;
  arena_header *h = (arena_header *)g_base;
  ts_lock(&h->mu);
  int64_t off = h->head[c];
  block_header *b;
  if (off) {
    b = (block_header *)(g_base + off);
    h->head[c] = b->next;
  } else {
    /* a block of a page or more starts on a page, so its pages can be given back */
    int64_t align = size < PAGE ? size : PAGE;
    int64_t start = (h->top + align - 1) / align * align;
    if (start + size > g_size) {
      pthread_mutex_unlock(&h->mu);
      return NULL;
    }
    h->top = start + size;
    off = start;
    b = (block_header *)(g_base + off);
  }
  h->used += size;
  pthread_mutex_unlock(&h->mu);
  b->magic = MAGIC;
  b->cls = c;
  b->next = 0;
  /* Zeroed: pages given back read as zero, so only a reused small block is cleared (and
   * a large one's header page). */
  char *user = (char *)b + ALIGN;
  if (size < GIVE_BACK) {
    memset(user, 0, (size_t)(size - ALIGN));
  } else {
    memset(user, 0, PAGE - ALIGN);
  }
  return user;
}

void ts_arena_free(void *p) {
  if (!p) return;
  if (!ts_arena_contains(p)) {
    free(p);
    return;
  }
  block_header *b = (block_header *)((char *)p - ALIGN);
  if (b->magic != MAGIC) abort(); /* not a block of the region: memory is corrupt */
  int64_t c = b->cls, size = (int64_t)1 << c;
  b->magic = 0;
  if (size >= GIVE_BACK) madvise((char *)b + PAGE, (size_t)(size - PAGE), MADV_REMOVE);
  arena_header *h = (arena_header *)g_base;
  ts_lock(&h->mu);
  b->next = h->head[c];
  h->head[c] = (char *)b - g_base;
  h->used -= size;
  pthread_mutex_unlock(&h->mu);
}

static void *mj_alloc(size_t n) { return ts_arena_alloc((int64_t)n); }

int64_t ts_arena_hook_mujoco(void) {
  if (!g_base) return -1;
  if (mju_user_malloc == mj_alloc) return 0;
  if (mju_user_malloc || mju_user_free) return -1;
  mju_user_free = ts_arena_free;
  mju_user_malloc = mj_alloc;
  return 0;
}

static int model_shared(const mjModel *m) { return m && ts_arena_contains(m) && ts_arena_contains(m->buffer); }
static int data_shared(const mjData *d) {
  return d && ts_arena_contains(d) && ts_arena_contains(d->buffer) && ts_arena_contains(d->arena);
}

int64_t ts_arena_session_shared(const ts_session *s) {
  if (!ts_arena_contains(s)) return 1;
  for (int64_t w = 0; w < s->nworlds; w++) {
    if (!model_shared(s->wm[w]) || !data_shared(s->wd[w])) return 2;
  }
  for (int i = 0; i < 2; i++) {
    const ts_arm *a = &s->arm[i];
    if (!model_shared(a->m) || !data_shared(a->d)) return 3;
    if (!model_shared(a->pm) || !data_shared(a->pd)) return 2;
  }
  if (!ts_arena_contains(s->ring)) return 4;
  if (!ts_arena_contains(s->tel_buf)) return 5;
  if (s->pa_tel_buf && !ts_arena_contains(s->pa_tel_buf)) return 6;
  if (s->noise_len > 0 && !ts_arena_contains(s->noise)) return 7;
  if (s->deliver && !ts_arena_contains(s->deliver)) return 8;
  if (s->net_code && !ts_arena_contains(s->net_code)) return 8;
  if (s->script_rows > 0 && !ts_arena_contains(s->script)) return 9;
  return 0;
}
