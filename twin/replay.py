"""``vtrack replay``: publish a recording on the bus as it was recorded.

Same keys (``vtrack/<rig>/<run>/<instrument>``) and the very bytes of the file, in the
file's log-time order, each message at its recorded time offset divided by
``speed``: a monitor or a DAQ test cannot tell a replay from a live run. Timing: the
loop sleeps to 2 ms before a message's due time and spins the rest, so its puts keep
the recorded gaps to hundredths of a millisecond; it reads the file only half a
second ahead of its puts, in their slack, so a recording of any length replays in
little memory; what a subscriber sees adds the bus's
delivery, including the wake-up of its receiving thread. ``latency_qos`` asks the kernel
to keep idle CPUs out of halt for the replay's duration (:mod:`twin.latency_qos`): on a
rig PC that saves the deep C-state exits; off by default because on a CPU-quota'd
virtual machine the polling CPUs use up the quota and the host then stops the guest
for tens of milliseconds (measured: BENCHMARKS.md, "Replay timing").
"""

from __future__ import annotations

import struct
import sys
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError

from recordings.mcap_file import Recording, RecordingError
from twin.bus import DEFAULT_ENDPOINT, instrument_key, open_session
from twin.latency_qos import LatencyQos


AHEAD_S = 0.2  # read messages up to this much wall time ahead of the replay clock
AHEAD_BYTES = 8 << 20  # but hold no more than this
SLACK_S = 0.005  # and only while the next put is at least this far off,
DRAIN_S = 0.010  # and the last one this far back (its bytes still leaving on the bus)


class _ReadAhead:
    """The recording's messages, read from the file a little ahead of their puts.

    The replay holds only the next ``AHEAD_S`` of messages (at most ``AHEAD_BYTES``),
    not the recording: an hour of rig data is 15 GB. Reading happens in the slack
    before a put's due time, so a chunk read (512 KB, uncompressed) never delays a put
    that is due; only when nothing is buffered (a replay faster than the file can be
    read) does a read block."""

    def __init__(self, path: Path, it: Iterator[tuple[str, int, bytes]]) -> None:
        self._path = path
        self._read = 0
        self._it = it
        self._buf: deque[tuple[str, int, bytes]] = deque()
        self._bytes = 0
        self._done = False

    def _pull(self) -> None:
        try:
            msg = next(self._it)
        except StopIteration:
            self._done = True
            return
        except (McapError, EOFError, ValueError, AssertionError, OverflowError, struct.error) as exc:
            raise RecordingError(f"{self._path}: damaged after message {self._read} ({exc})") from None
        self._buf.append(msg)
        self._bytes += len(msg[2])
        self._read += 1

    def next(self) -> tuple[str, int, bytes] | None:
        if not self._buf and not self._done:
            self._pull()
        if not self._buf:
            return None
        msg = self._buf.popleft()
        self._bytes -= len(msg[2])
        return msg

    def fill(self, due: float, log_time_ns: int, speed: float) -> None:
        """Read ahead while the put due at ``due`` (monotonic s), of the message logged
        at ``log_time_ns``, leaves time."""
        while (not self._done and self._bytes < AHEAD_BYTES and time.monotonic() < due - SLACK_S
               and (not self._buf or (self._buf[-1][1] - log_time_ns) / 1e9 / speed < AHEAD_S)):
            self._pull()


def replay(path: Path, speed: float = 1.0, loop: bool = False, rig: str | None = None, run: str | None = None,
           listen: list[str] | None = None, connect: list[str] | None = None, progress: bool = True,
           lossless: bool = False, latency_qos: bool = False) -> dict[str, Any]:
    """Publish ``path``; ``lossless`` publishes with ``BLOCK`` (a slow subscriber then
    slows the replay instead of losing blocks: for DAQ tests that must see every block);
    ``latency_qos`` holds the CPUs out of halt while replaying (summary ``latency_qos``
    says whether the OS granted it)."""
    if not 0.01 <= speed <= 1000:
        raise ValueError(f"--speed must be in [0.01, 1000], got {speed:g}")
    rec = Recording(path)
    try:
        meta = rec.metadata.get("vtrack.run", {})
        rig = rig or meta.get("rig", "vtrack1")
        run = run or meta.get("run", "replay")
        span = rec.log_time_range_ns()
        if span is None:
            raise RecordingError(f"{path}: no messages to replay")
        return _publish(rec, span, speed, loop, rig, run, listen, connect, progress, lossless, latency_qos)
    finally:
        rec.close()


def _publish(rec: Recording, span: tuple[int, int], speed: float, loop: bool, rig: str, run: str,
             listen: list[str] | None, connect: list[str] | None, progress: bool, lossless: bool,
             latency_qos: bool) -> dict[str, Any]:
    import zenoh

    # no shared memory: its lazy set-up would hold one put 6-13 ms (twin.bus.config_dict)
    session = (open_session("client", connect=connect, shared_memory=False) if connect
               else open_session("router", listen=listen or [DEFAULT_ENDPOINT], shared_memory=False))
    pubs = {topic: session.declare_publisher(instrument_key(rig, run, topic),
                                             congestion_control=zenoh.CongestionControl.BLOCK if lossless
                                             else zenoh.CongestionControl.DROP,
                                             priority=zenoh.Priority.DATA)
            for topic in rec.topics()}
    time.sleep(0.2)  # let subscribers' interest reach the new publishers
    lt0 = span[0]
    span_s = (span[1] - lt0) / 1e9
    late = []
    n = 0
    passes = 0
    qos = LatencyQos(0)
    try:
        if latency_qos:
            qos.acquire()
        while True:
            ahead = _ReadAhead(rec.path, rec.messages())
            ahead.fill(float("inf"), lt0, speed)  # the first AHEAD_S before the clock starts
            wall0 = time.monotonic()
            last_print = last_put = wall0
            while (msg := ahead.next()) is not None:
                topic, lt, data = msg
                due = wall0 + (lt - lt0) / 1e9 / speed
                now = time.monotonic()
                if due - now > SLACK_S + DRAIN_S:
                    # reading right after a burst of puts takes the CPU from the bus
                    # threads still sending it (measured: gaps 1-2 ms off at p95)
                    if now < last_put + DRAIN_S:
                        time.sleep(last_put + DRAIN_S - now)
                    ahead.fill(due, lt, speed)
                    now = time.monotonic()
                if due - now > 0.002:
                    time.sleep(due - now - 0.002)
                while time.monotonic() < due:
                    pass
                pubs[topic].put(data)
                last_put = time.monotonic()
                late.append(last_put - due)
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
    return {"file": str(rec.path), "lossless": lossless, "rig": rig, "run": run, "messages": n, "passes": passes, "span_s": span_s,
            "speed": speed, "latency_qos": qos.status, "late_ms_median": late_ms[len(late_ms) // 2] if late_ms else None,
            "late_ms_max": late_ms[-1] if late_ms else None,
            "late_ms_p99": late_ms[int(0.99 * (len(late_ms) - 1))] if late_ms else None,
            "late_max_at": int(max(range(len(late)), key=late.__getitem__)) if late else None}
