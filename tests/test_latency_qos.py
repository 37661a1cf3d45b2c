"""The replay's wake-up latency request, checked against what the kernel does with it."""

from __future__ import annotations

import glob
import os
import time
from pathlib import Path

import pytest

from twin.latency_qos import DEVICE, LatencyQos


def _halts() -> int:
    """Entries into a halting idle state (any but POLL), all CPUs together."""
    n = 0
    for d in glob.glob("/sys/devices/system/cpu/cpu*/cpuidle/state*"):
        if Path(d, "name").read_text().strip() != "POLL":
            n += int(Path(d, "usage").read_text())
    return n


def test_a_missing_device_is_reported_not_raised(tmp_path):
    q = LatencyQos(0, device=str(tmp_path / "cpu_dma_latency"))
    with q:
        assert q.status.startswith("unavailable:") and "cpu_dma_latency" in q.status


@pytest.mark.skipif(not os.access(DEVICE, os.W_OK) or not glob.glob("/sys/devices/system/cpu/cpu0/cpuidle/state*"),
                    reason="needs write access to /dev/cpu_dma_latency and a cpuidle driver")
def test_held_request_keeps_idle_cpus_out_of_halt():
    h = _halts()
    time.sleep(0.5)
    free = _halts() - h
    with LatencyQos(0) as q:
        assert q.status == "held"
        h = _halts()
        time.sleep(0.5)
        held = _halts() - h
    h = _halts()
    time.sleep(0.5)
    after = _halts() - h
    assert free >= 5 and after >= 5, (free, after)  # an idle machine halts its CPUs ...
    assert held <= 0.1 * min(free, after), (free, held, after)  # ... but not while the request is held
