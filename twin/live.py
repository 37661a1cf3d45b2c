"""``vtrack run``: solver -> instruments -> bus (and MCAP), one process orchestrating.

The run finds a solver on the bus (``vtrack/<rig>/solver/info``) or starts one as a
child process, asks it to start, and turns each physical state block into the rig's
instrument blocks (:mod:`sensors`), published one key per instrument and written, the
same bytes, to the recording. Sequence numbers on the solver's stream make loss
visible; a solver that dies or stalls ends the run with one line on stderr, a non-zero
exit, and a finished recording of everything up to that point.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from recordings.block_schema import encode
from recordings.mcap_file import RecordingWriter, channel_metadata, run_metadata
from solver_bridge.rolling import BLOCK_SAMPLES
from solver_bridge.state_wire import unpack
from twin.bus import DEFAULT_ENDPOINT, control_key, instrument_key, open_session, state_key
from twin.config import RigConfig, dump_config, rig_metadata
from twin.rig_stream import RigStream


class RunFailed(Exception):
    """The run could not go on (message: one line for the user)."""


@dataclass
class RunOptions:
    duration_s: float = 10.0
    realtime: bool = False
    record: Path | None = None
    rig: str = "vtrack1"
    run: str | None = None
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    block_samples: int = BLOCK_SAMPLES
    stall_timeout_s: float = 5.0
    solver_start_timeout_s: float = 120.0
    compensation: bool | None = None
    progress: bool = True


def _query(session: Any, key: str, payload: bytes | None = None, timeout: float = 1.0) -> dict[str, Any] | None:
    for r in session.get(key, payload=payload, timeout=timeout):
        if r.ok is not None:
            return json.loads(r.ok.payload.to_bytes())
    return None


def _alive(session: Any, rig: str) -> bool:
    """Is the solver's liveliness token on the bus?"""
    return any(r.ok is not None for r in session.liveliness().get(control_key(rig, "alive"), timeout=2.0))


def run_live(cfg: RigConfig, opt: RunOptions) -> dict[str, Any]:
    """Run the twin; returns a summary. Raises :class:`RunFailed` (exit 1) with the
    recording finished, or ``ValueError`` for bad input (exit 2)."""
    import zenoh

    run = opt.run or time.strftime("r%Y%m%d-%H%M%S")
    if opt.connect:
        session = open_session("client", connect=opt.connect)
        endpoint = opt.connect[0]
    else:
        listen = opt.listen or [DEFAULT_ENDPOINT]
        session = open_session("router", listen=listen)
        endpoint = listen[0]
    proc: subprocess.Popen | None = None
    writer: RecordingWriter | None = None
    summary: dict[str, Any] = {"run": run, "rig": opt.rig, "endpoint": endpoint, "instruments": {}}
    inbox: queue.Queue = queue.Queue()
    try:
        # --- a solver ------------------------------------------------------------
        info = _query(session, control_key(opt.rig, "info"), timeout=1.0)
        if info is None:
            # the solver's own messages go to a log file (a pipe nobody reads could fill and stall it)
            solver_log = tempfile.NamedTemporaryFile("w+", prefix="vtrack-solver-", suffix=".log", delete=False)
            summary["solver_log"] = solver_log.name
            proc = subprocess.Popen([sys.executable, "-m", "twin.cli", "solver", "--connect", endpoint, "--rig", opt.rig],
                                    stdout=subprocess.DEVNULL, stderr=solver_log, text=True)
            t0 = time.monotonic()
            while info is None:
                if proc.poll() is not None:
                    tail = Path(solver_log.name).read_text().strip().splitlines()[-1:]
                    raise RunFailed(f"solver process exited at start-up (code {proc.returncode})"
                                    + (f": {tail[0]}" if tail else ""))
                if time.monotonic() - t0 > opt.solver_start_timeout_s:
                    raise RunFailed(f"no solver answered on {endpoint} within {opt.solver_start_timeout_s:g} s")
                info = _query(session, control_key(opt.rig, "info"), timeout=0.5)
        summary["solver"] = {"pid": info.get("pid"), "started_here": proc is not None}
        sub = session.declare_subscriber(state_key(opt.rig, run), lambda s: inbox.put(s.payload.to_bytes()))
        ins = cfg.instruments(compensation=opt.compensation)
        stream = RigStream(ins, run, np.asarray(cfg.track.layout.spans_m(), float))
        pubs: dict[str, Any] = {}
        counts: dict[str, int] = {}
        start_ns = time.time_ns()
        if opt.record is not None:
            meta = {
                "vtrack.run": run_metadata(run, opt.rig, "simulated", start_ns, duration_s=str(opt.duration_s),
                                           effects=json.dumps(cfg.effects), condition=json.dumps(cfg.condition.__dict__)),
                "vtrack.rig": rig_metadata(cfg),
                "vtrack.sensors": {s.name: json.dumps({"type": s.type, "location": s.location, "axis": s.axis,
                                                       "unit": s.unit, **s.calibration.__dict__})
                                   for s in ins.set.sensors},
            }
            meta["vtrack.sensors"]["daq"] = json.dumps(ins.set.daq.__dict__)
            writer = RecordingWriter(opt.record, meta)
        req = {"run": run, "config_toml": dump_config(cfg), "duration_s": opt.duration_s,
               "block_samples": opt.block_samples}
        reply = _query(session, control_key(opt.rig, "start"), json.dumps(req).encode(), timeout=10.0)
        if reply is None:
            raise RunFailed("the solver did not answer the start request")
        if not reply.get("ok"):
            if reply.get("bad_input"):
                raise ValueError(reply.get("error", "bad start request"))
            raise RunFailed(f"solver refused the run: {reply.get('error')} (wait for it to end, or give --rig NAME "
                            "for a solver of this run's own on the same hub)")
        # --- the stream ------------------------------------------------------------
        if opt.progress:
            from twin.setup_note import setup_message

            print(f"vtrack run {run}: solver set-up: {setup_message(cfg)}", file=sys.stderr, flush=True)
        expected = 0
        wall0 = time.monotonic()
        last_rx = wall0
        last_progress = wall0
        sim_s = 0.0
        first_rx: float | None = None
        sim_first: float | None = None
        while True:
            try:
                data = inbox.get(timeout=0.25)
            except queue.Empty:
                if opt.progress and first_rx is None and time.monotonic() - last_progress > 15.0:
                    last_progress = time.monotonic()
                    print(f"vtrack run {run}: solver set-up, {last_progress - wall0:.0f} s so far", file=sys.stderr,
                          flush=True)
                if proc is not None and proc.poll() is not None:
                    raise RunFailed(f"solver process died mid-run (exit code {proc.returncode}) at {sim_s:.2f} s of "
                                    f"{opt.duration_s:g} s") from None
                if time.monotonic() - last_rx > opt.stall_timeout_s:
                    # silent for a while: busy (building the modal basis takes minutes on a
                    # cold cache, and the solver's Python may not answer queries then) or gone?
                    if not _alive(session, opt.rig):
                        raise RunFailed(f"solver vanished from the bus at {sim_s:.2f} s of {opt.duration_s:g} s "
                                        f"(no data for {opt.stall_timeout_s:g} s, no liveliness token)") from None
                    last_rx = time.monotonic()
                continue
            last_rx = time.monotonic()
            if first_rx is None:
                first_rx = last_rx
            header, arrays = unpack(data)
            if header["seq"] != expected:
                raise RunFailed(f"solver stream gap: block {expected} expected, {header['seq']} received")
            expected += 1
            if "error" in header:
                raise RunFailed(f"solver failed at {sim_s:.2f} s: {header['error']}")
            if header.get("end"):
                break
            for b in stream.blocks(arrays):
                payload = encode(b)
                pub = pubs.get(b.instrument)
                if pub is None:
                    pub = session.declare_publisher(instrument_key(opt.rig, run, b.instrument),
                                                    congestion_control=zenoh.CongestionControl.DROP,
                                                    priority=zenoh.Priority.DATA)
                    pubs[b.instrument] = pub
                pub.put(payload)
                if writer is not None:
                    writer.write(b.instrument, payload, start_ns + int(round(b.t0_s * 1e9)), channel_metadata(b))
                counts[b.instrument] = counts.get(b.instrument, 0) + b.values.shape[0]
            sim_s = (header["first_sample"] + header["n"]) / header["fs"]
            if opt.realtime:
                # rig time runs with the wall clock from the first block on (the solver's
                # set-up before it is not rig time)
                if sim_first is None:
                    sim_first = sim_s
                ahead = (sim_s - sim_first) - (time.monotonic() - (first_rx or wall0))
                if ahead > 0:
                    time.sleep(ahead)
            if opt.progress and time.monotonic() - last_progress > 1.0:
                last_progress = time.monotonic()
                print(f"vtrack run {run}: {sim_s:.1f} / {opt.duration_s:g} s simulated", file=sys.stderr, flush=True)
        wall = time.monotonic() - wall0
        # streaming: from the first block to the end (the solver's set-up - model, modal
        # basis, kernel - excluded), comparable with the bare solver's blocks loop
        stream_s = time.monotonic() - (first_rx or wall0)
        first_block_s = (first_rx or wall0) - wall0
        summary.update({"duration_s": sim_s, "wall_s": wall, "real_time_factor": sim_s / wall if wall > 0 else None,
                        "setup_s": first_block_s,
                        "streaming_real_time_factor": (sim_s - opt.block_samples / header.get("fs", 51200.0)) / stream_s
                        if stream_s > 0 else None,
                        "daq_rate_hz": ins.rate, "blocks": expected - 1})
        summary["instruments"] = {k: {"samples": v, "messages": stream.sequences[k]} for k, v in counts.items()}
        sub.undeclare()
        return summary
    except KeyboardInterrupt:
        _query(session, control_key(opt.rig, "stop"), timeout=1.0)
        raise
    finally:
        if writer is not None:
            writer.close()
            summary["recording"] = {"path": str(opt.record), "messages": writer.n_messages, "bytes": writer.n_bytes}
        if proc is not None:
            if proc.poll() is None:
                _query(session, control_key(opt.rig, "exit"), timeout=1.0)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        session.close()

