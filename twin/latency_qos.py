"""Hold the CPUs out of their idle (halt) state while a timing-critical loop runs.

Linux's PM QoS interface: while a process keeps ``/dev/cpu_dma_latency`` open with a
requested wake-up latency of 0 us, the cpuidle governor picks the polling idle state
instead of halting (what ``cyclictest`` and real-time DAQ software do), so a woken thread
does not pay a C-state exit. The request is system-wide: it also wakes a subscriber's
receiving thread on time. It costs idle CPUs their power saving while held.

On this project's 2-vCPU Firecracker guest (haltpoll governor) it cut a 10 ms
``time.sleep``'s overshoot from 0.21 / 0.46 / 3.0 ms (median / p99 / max) to
0.07 / 0.12 / 0.15 ms in one measurement, but in others made the tail worse (p99 2.1 ms
against 0.26): the polling vCPUs use up the guest's CPU quota and the host then stops it
for milliseconds - replays with the request held had their worst gaps at 20-27 ms. So
``vtrack replay`` asks for it only with ``--latency-qos``: for a rig PC, not a VM.

Opening the device needs root (or a udev rule granting it); without it the loop runs
unchanged and the caller reports why.
"""

from __future__ import annotations

import os
import struct
from types import TracebackType

DEVICE = "/dev/cpu_dma_latency"


class LatencyQos:
    """Context manager requesting ``max_latency_us`` wake-up latency; ``status`` is
    ``"held"`` or ``"unavailable: <reason>"``."""

    def __init__(self, max_latency_us: int = 0, device: str = DEVICE) -> None:
        self.max_latency_us = int(max_latency_us)
        self.device = device
        self.status = "not requested"
        self._fd: int | None = None

    def __enter__(self) -> LatencyQos:
        return self.acquire()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()

    def acquire(self) -> LatencyQos:
        """Make the request (idempotent); never raises: ``status`` says what happened."""
        if self._fd is not None:
            return self
        try:
            fd = os.open(self.device, os.O_WRONLY)
        except OSError as e:
            self.status = f"unavailable: {self.device}: {e.strerror}"
            return self
        try:
            os.write(fd, struct.pack("i", self.max_latency_us))  # the kernel reads a native s32
        except OSError as e:
            os.close(fd)
            self.status = f"unavailable: {self.device}: {e.strerror}"
            return self
        self._fd = fd
        self.status = "held"
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the file withdraws the request
            self._fd = None
