"""``vtrack replay``: publish a recording on the bus as it was recorded.

Same keys (``vtrack/<rig>/<run>/<instrument>``) and the very bytes of the file, in the
file's log-time order, each message at its recorded time offset divided by
``speed``: a monitor or a DAQ test cannot tell a replay from a live run. Timing: the
loop sleeps to 2 ms before a message's due time and spins the rest, so its puts keep
the recorded gaps to hundredths of a millisecond; what a subscriber sees adds the bus's
delivery, including the wake-up of its receiving thread. ``latency_qos`` asks the kernel
to keep idle CPUs out of halt for the replay's duration (:mod:`twin.latency_qos`): on a
rig PC that saves the deep C-state exits; off by default because on a CPU-quota'd
virtual machine the polling CPUs use up the quota and the host then stops the guest
for tens of milliseconds (measured: BENCHMARKS.md, "Replay timing").
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from recordings.mcap_file import Recording, RecordingError
from twin.bus import DEFAULT_ENDPOINT, instrument_key, open_session
from twin.latency_qos import LatencyQos


def replay(path: Path, speed: float = 1.0, loop: bool = False, rig: str | None = None, run: str | None = None,
           listen: list[str] | None = None, connect: list[str] | None = None, progress: bool = True,
           lossless: bool = False, latency_qos: bool = False) -> dict[str, Any]:
    """Publish ``path``; ``lossless`` publishes with ``BLOCK`` (a slow subscriber then
    slows the replay instead of losing blocks: for DAQ tests that must see every block);
    ``latency_qos`` holds the CPUs out of halt while replaying (summary ``latency_qos``
    says whether the OS granted it)."""
    import zenoh

    if not 0.01 <= speed <= 1000:
        raise ValueError(f"--speed must be in [0.01, 1000], got {speed:g}")
    rec = Recording(path)
    meta = rec.metadata.get("vtrack.run", {})
    rig = rig or meta.get("rig", "vtrack1")
    run = run or meta.get("run", "replay")
    msgs = list(rec.messages())
    rec.close()
    if not msgs:
        raise RecordingError(f"{path}: no messages to replay")
    # no shared memory: its lazy set-up would hold one put 6-13 ms (twin.bus.config_dict)
    session = (open_session("client", connect=connect, shared_memory=False) if connect
               else open_session("router", listen=listen or [DEFAULT_ENDPOINT], shared_memory=False))
    pubs: dict[str, Any] = {}
    for topic, _lt, _d in msgs:
        if topic not in pubs:
            pubs[topic] = session.declare_publisher(instrument_key(rig, run, topic),
                                                    congestion_control=zenoh.CongestionControl.BLOCK if lossless
                                                    else zenoh.CongestionControl.DROP,
                                                    priority=zenoh.Priority.DATA)
    time.sleep(0.2)  # let subscribers' interest reach the new publishers
    lt0 = msgs[0][1]
    span_s = (msgs[-1][1] - lt0) / 1e9
    late = []
    n = 0
    passes = 0
    qos = LatencyQos(0)
    try:
        if latency_qos:
            qos.acquire()
        while True:
            wall0 = time.monotonic()
            last_print = wall0
            for topic, lt, data in msgs:
                due = wall0 + (lt - lt0) / 1e9 / speed
                now = time.monotonic()
                if due - now > 0.002:
                    time.sleep(due - now - 0.002)
                while time.monotonic() < due:
                    pass
                pubs[topic].put(data)
                late.append(time.monotonic() - due)
                n += 1
                if progress and time.monotonic() - last_print > 1.0:
                    last_print = time.monotonic()
                    print(f"vtrack replay: {(lt - lt0) / 1e9:.1f} / {span_s:.1f} s", file=sys.stderr)
            passes += 1
            if not loop:
                break
    except KeyboardInterrupt:
        pass
    finally:
        qos.release()
        session.close()
    late_ms = sorted(x * 1e3 for x in late)
    return {"file": str(path), "lossless": lossless, "rig": rig, "run": run, "messages": n, "passes": passes, "span_s": span_s,
            "speed": speed, "latency_qos": qos.status, "late_ms_median": late_ms[len(late_ms) // 2] if late_ms else None,
            "late_ms_max": late_ms[-1] if late_ms else None,
            "late_ms_p99": late_ms[int(0.99 * (len(late_ms) - 1))] if late_ms else None,
            "late_max_at": int(max(range(len(late)), key=late.__getitem__)) if late else None}
