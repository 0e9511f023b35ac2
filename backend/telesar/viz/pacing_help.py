"""What the runner's pacing figures mean (the 3D viewer's help text; the console's
tooltips say the same, in frontend_static/js/pacing.js)."""

from __future__ import annotations

import viser

PACING_HELP = """\
**RTF** (real-time factor): sim time / wall time over the last ~2 s; 1.00 is real time.
Below ~0.95 the machine cannot keep up and the twin runs in slow motion (its physics stays
right: every tick is 1 ms of sim time). Worry when it stays below 0.9.

**overruns**: ticks that finished after their due time (a tick is due 1 ms after the one
before). A few per second on a busy machine are harmless: the runner catches up by running
several ticks in one pass, within the max lag (0.1 s by default).

**slipped ticks**: ticks given up after the sim fell more than the max lag behind the wall
clock; the sim time then stays that much behind (nothing is simulated twice or skipped
inside the physics). Any at all means the machine was too busy (other programs, too many
sessions): close some, or raise `TELESAR_MAX_LAG_S`.

**lateness p99**: the 99th percentile of how late ticks finished over the last 1000 ticks
[ms]. A few ms is fine for viewing (the picture updates ~30 times a second); it says
nothing about the control law, which always sees exactly 1 ms per tick.
"""


def add_pacing_help(server: viser.ViserServer) -> viser.GuiMarkdownHandle:
    """A collapsed folder explaining the status line's pacing figures."""
    with server.gui.add_folder(
        "What RTF, overruns, slipped ticks, lateness mean", order=90, expand_by_default=False
    ):
        return server.gui.add_markdown(PACING_HELP)
