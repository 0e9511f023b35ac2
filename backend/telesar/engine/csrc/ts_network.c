/* The network model of the compiled tick: sim/channel.py's ring path (`_Direction.deliver`)
 * on the schedules Python computes per batch from sim/network.py's links, the fixed delay
 * line's counters (the energy telemetry row's ages and losses: ts_pa_close_tick). */
#include <string.h>

#include "ts_engine.h"

/* Per direction, as _Direction.deliver: the shared-memory shortcut delivers this tick's
 * frame (no age); otherwise the frame of send tick j from the ring, or the frame delivered
 * last if it is that one again (it may have left the ring under heavy loss). */
void ts_net_deliver(ts_session *s, int64_t k, const double **to_slave, const double **to_master) {
  int64_t t = s->net_tick, cap = s->ring_cap;
  const double **out[2] = {to_slave, to_master};
  for (int d = 0; d < 2; d++) {
    const double *ring = s->ring + d * cap * TS_FRAME;
    double *held = s->net_held + d * TS_FRAME;
    int64_t j = s->deliver[2 * k + d], code = s->net_code[2 * k + d];
    if (code & TS_NET_IDEAL) {
      s->net_sent[d]++;
      j = t;
    } else {
      s->net_sent[d] += (code & TS_NET_SENT) != 0;
      s->net_lost[d] += (code & TS_NET_LOST) != 0;
      s->net_age[d] = t - j;
    }
    if (j != s->net_held_tick[d]) {
      memcpy(held, ring + (j % cap) * TS_FRAME, TS_FRAME * sizeof(double));
      s->net_held_tick[d] = j;
    }
    *out[d] = held;
  }
  s->net_tick = t + 1;
}

/* The fixed delay line's counters (Channel.exchange, legacy): one packet each way, the age
 * of the frame delivered is the delay once the line has filled. */
void ts_net_fixed_delay(ts_session *s) {
  int64_t t = s->net_tick, age = t < s->delay ? t : s->delay;
  for (int d = 0; d < 2; d++) {
    s->net_sent[d]++;
    s->net_age[d] = age;
  }
  s->net_tick = t + 1;
}
