/* A worker process: the runner core's loop in a forked child (see ts_arena.h).
 *
 * The child runs only C: the loop, the tick, mj_step, over memory of the shared region
 * (the runner core, its paces and every session's buffers). It takes no lock the server's
 * other threads could have held at the fork (no allocation, no stdio), so forking a
 * multi-threaded server is safe for it. */
#define _GNU_SOURCE
#include <errno.h>
#include <signal.h>
#include <stdint.h>
#include <sys/prctl.h>
#include <sys/syscall.h>
#include <unistd.h>

#include "ts_arena.h"
#include "ts_runner.h"

int64_t ts_worker_spawn(struct ts_runner *r, int64_t idle_ns, int64_t saturated_ns, int64_t yield_ns) {
  if (!ts_arena_contains(r)) return -EINVAL;
  pid_t parent = getpid();
  pid_t pid = fork();
  if (pid < 0) return -errno;
  if (pid > 0) return pid;
  /* the child */
  prctl(PR_SET_PDEATHSIG, SIGKILL);
  if (getppid() != parent) _exit(3); /* the server died before the line above */
  prctl(PR_SET_NAME, "telesar-worker", 0, 0, 0);
  /* Ctrl-C reaches the whole process group: the server stops its workers itself. The
   * server's handlers (Python's) must not run here. */
  signal(SIGINT, SIG_IGN);
  signal(SIGTERM, SIG_DFL);
  signal(SIGPIPE, SIG_IGN);
  sigset_t none;
  sigemptyset(&none);
  sigprocmask(SIG_SETMASK, &none, NULL);
  /* no copy of the server's sockets and files: the port closes when the server exits */
  syscall(SYS_close_range, 3U, ~0U, 0U);
  ts_runner_loop(r, idle_ns, saturated_ns, yield_ns);
  _exit(0);
}
