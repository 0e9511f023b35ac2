"""Keep idle cores polling, not halting, while real-time sessions run (Linux PM QoS).

Between two 1 kHz passes a stepping thread sleeps; an idle core then halts (a deep
C-state, or on a virtual machine a halt that hands the physical core to the host), and the
next pass starts with cold caches: measured here, a compiled tick right after a 1 ms sleep
costs ~80-120 us of CPU against ~17 us back to back (`benchmarks/footprint.py`). Writing a
wake-up latency of 0 us to `/dev/cpu_dma_latency` (and keeping the file open) asks the
kernel's cpuidle governor for its polling idle state only: an idle core spins on its
run queue, so it wakes at once and keeps its caches. It is the request real-time test
tools make (cyclictest does by default). The cost is power: idle cores do not sleep. Other
threads are not slowed: polling idle runs only when nothing else is runnable.

The request lasts while the file stays open and ends when it is closed (or the process
exits). Opening the device needs root (or its file mode); otherwise nothing changes and
`granted` says so.
"""

from __future__ import annotations

import os
import struct

DEVICE = "/dev/cpu_dma_latency"


class IdlePolling:
    """A PM QoS request for `latency_us` [us] of wake-up latency, held until `release`."""

    def __init__(self, latency_us: int = 0, device: str | None = None) -> None:
        self.latency_us, self.device = latency_us, DEVICE if device is None else device
        self._fd: int | None = None
        self.granted = "default (not requested)"

    def acquire(self) -> str:
        """Make the request; returns what was granted, e.g. "poll (cpu_dma_latency 0 us)"
        or "default (not permitted: ...)"."""
        if self._fd is not None:
            return self.granted
        try:
            fd = os.open(self.device, os.O_WRONLY | os.O_CLOEXEC)
        except OSError as exc:
            self.granted = f"default (not permitted: {self.device}: {exc.strerror})"
            return self.granted
        try:
            os.write(fd, struct.pack("i", self.latency_us))  # a binary int32, as the kernel reads it
        except OSError as exc:
            os.close(fd)
            self.granted = f"default (refused: {exc.strerror})"
            return self.granted
        self._fd = fd
        self.granted = f"poll (cpu_dma_latency {self.latency_us} us)"
        return self.granted

    def release(self) -> None:
        """End the request (the kernel drops it when the file closes)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
            self.granted = "default (released)"

    @property
    def held(self) -> bool:
        return self._fd is not None
