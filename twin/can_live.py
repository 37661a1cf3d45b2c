"""CAN emulation from a live twin: the instrument streams of ``vtrack run`` over zenoh,
turned into CAN sensor frames as they arrive.

The emulator is a client of the run's hub, subscribed to ``vtrack/<rig>/**`` (the
instrument streams a live monitor gets). Each sensor's samples go through the same
streaming converter and framing as from a file (:mod:`sensors.can_emulator`), so a
live emulation sends the frames a file emulation of the run's recording would.

Timing: frame times are the sensors' sample times since the start of the run. The
first frame goes out ``latency_s`` after the first block arrives and every later one
at its due time on that clock; a run that publishes faster than real time (``vtrack
run`` without ``--realtime``) is buffered here and paced, one slower than real time
makes the frames late (``max_late_s`` in the summary). The instrument streams are
droppable for live subscribers: a block the emulator never got is a gap in that
sensor's frames (its counter jumps; counted as ``lost_frames``), never filled in.
"""

from __future__ import annotations

import queue
import time
from pathlib import Path
from typing import Any

from recordings.block_schema import BlockDecodeError, decode
from sensors.can_emulator import (CanSender, Decimator, FaultInjector, FrameAssembler, Faults, _prepare,
                                  decimation)
from sensors.sensor_set import SensorSet
from twin.bus import DEFAULT_ENDPOINT, BusError, open_session


class NoLiveRun(ValueError):
    """No instrument data from a live run within the wait."""


def run_live_emulation(rig: str, connect: list[str], interface: str, channel: str, fd: bool, rate_hz: float,
                       bitrate: float, data_bitrate: float, log: Path | None, sset: SensorSet | None = None,
                       max_load: float = 0.8, faults: Faults | None = None, wait_s: float = 30.0,
                       idle_exit_s: float = 2.0, latency_s: float = 0.2, seconds: float | None = None,
                       realtime: bool = True) -> dict[str, Any]:
    """Emulate the sensors of the live run on ``rig`` until its streams have been quiet
    for ``idle_exit_s`` (or ``seconds`` of sensor time are sent)."""
    sensors, p, db = _prepare(sset, rate_hz, fd, bitrate, data_bitrate, max_load)
    by_inst = {s.instrument: s for s in sensors}
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    endpoints = connect or [DEFAULT_ENDPOINT]
    t_start = time.monotonic()
    session = None
    while session is None:  # the hub may come up after us
        try:
            session = open_session("client", connect=endpoints)
        except BusError as exc:  # one line already (twin.bus)
            if "no vtrack hub" not in str(exc):
                raise NoLiveRun(str(exc)) from None
            if time.monotonic() - t_start > wait_s:
                raise NoLiveRun(f"no vtrack hub at {', '.join(endpoints)} after {wait_s:g} s: start `vtrack run` "
                                "first, or give its endpoint with --connect") from None
            time.sleep(0.2)
    sub = session.declare_subscriber(f"vtrack/{rig}/**", lambda s: inbox.put(s.payload.to_bytes()))
    asm = FrameAssembler(sensors, rate_hz, fd)
    inject = FaultInjector(faults or Faults(), rate_hz, db)
    conv: dict[str, Decimator] = {}
    next_seq: dict[str, int] = {}
    run_id: str | None = None
    gaps = 0
    tx: CanSender | None = None
    last_rx = None
    n_blocks = 0
    first_frame = None
    try:
        tx = CanSender(interface, channel, fd, log, realtime)
        done = False
        while not done:
            try:
                data = inbox.get(timeout=0.1)
            except queue.Empty:
                now = time.monotonic()
                if last_rx is None and now - t_start > wait_s:
                    raise NoLiveRun(f"no instrument data on vtrack/{rig}/** within {wait_s:g} s "
                                    f"(is `vtrack run --rig {rig}` running?)") from None
                if last_rx is not None and now - last_rx > idle_exit_s:
                    break
                continue
            try:
                b = decode(data)
            except BlockDecodeError:
                continue  # not an instrument block (another publisher under the prefix)
            s = by_inst.get(b.instrument)
            if s is None:
                continue
            if run_id is None:
                run_id = b.run
            elif b.run != run_id:
                continue  # a later run on the same rig: this emulation follows the first one
            last_rx = time.monotonic()
            n_blocks += 1
            exp = next_seq.get(s.message)
            if exp is None or b.sequence != exp:
                # the first block of this sensor, or the first after a lost one: (re)start
                # its converter and place the output by sample number since the run's start
                gaps += exp is not None
                q = decimation(b.rate_hz, rate_hz)
                d = conv[s.message] = Decimator(q)
                first_out = -(-b.first_sample // q)
                d.phase = first_out * q - b.first_sample
                place: int | None = first_out
            else:
                d, place = conv[s.message], None
            next_seq[s.message] = b.sequence + 1
            y = d.push(b.values)
            asm.push(s.message, y, place, gap=exp is not None)
            frames = asm.frames()
            if frames and tx.t0 is None:
                tx.t0 = time.monotonic() + latency_s - frames[0].t_s
                first_frame = frames[0].index
            items = list(inject(frames))
            items.sort(key=lambda x: x[0])  # drifting clocks reorder frames within a block
            for item in items:
                if seconds is not None and item[0] >= seconds:
                    done = True
                    break
                tx.send(*item)
        if not done:
            for item in sorted(inject(asm.frames(final=True)), key=lambda x: x[0]):
                if seconds is not None and item[0] >= seconds:
                    break
                tx.send(*item)
    finally:
        sub.undeclare()
        session.close()
        if tx is not None:
            tx.close()
    assert tx is not None
    return {"frames": tx.frames, "error_frames": tx.error_frames, "load": p["load"], "plan": p,
            "max_late_s": tx.max_late_s, "wall_s": time.monotonic() - t_start, "run": run_id, "blocks": n_blocks,
            "stream_gaps": gaps, "lost_frames": asm.lost_frames,
            "first_frame": first_frame}
