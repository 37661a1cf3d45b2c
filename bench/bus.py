"""Bus, recording and live-twin benchmark (issue 5).

Run: ``.venv/bin/python bench/bus.py [--duration 10]``. Measures, on this machine:

1. zenoh publish -> receive latency across processes (median, p99) with the rig's
   messages (one block of one instrument: 2560 samples x 3 channels float64, 61 KB;
   7 instruments x 10 blocks/s = the rig's data rate at 25.6 kHz) and at 50x that rate;
   the publisher puts the send time (CLOCK_MONOTONIC, shared by processes) in front
   of the block bytes.
2. MCAP write and read throughput of the rig recording format (RecordingWriter,
   Recording.messages + decode).
3. ``vtrack run`` end to end (solver process, instruments, bus, recording) against the
   bare solver (in-process RollingRun blocks), the same duration and block size, and
   the run with a deliberately slow subscriber attached (its callback sleeps 50 ms per
   block): the run's pace and memory must not depend on it.
Writes the "Bus and recording (issue 5)" section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twin.bus import free_loopback_endpoint  # noqa: E402

INSTRUMENTS = ["wheel1/dynamometer", "wheel1/axlebox", "wheel2/dynamometer", "wheel2/axlebox", "track/s075/rail",
               "wheel1/position", "wheel2/position"]



def _block_bytes(i: int, instrument: str) -> bytes:
    from recordings.block_schema import Block, encode

    v = np.random.default_rng(i).standard_normal((2560, 3))
    return encode(Block(instrument, "bench", i, i * 2560, i * 0.1, 25600.0, ("X", "Y", "Z"), ("N", "N", "N"), v,
                        np.zeros(v.shape, bool)))


def child_sub(endpoint: str, n_expected: int, out: str) -> None:
    from twin.bus import open_session

    lat: list[float] = []
    done = threading.Event()

    def cb(s) -> None:  # noqa: ANN001
        b = s.payload.to_bytes()
        (t_send,) = struct.unpack_from("<q", b, 0)
        lat.append((time.monotonic_ns() - t_send) * 1e-6)
        if len(lat) >= n_expected:
            done.set()

    session = open_session("router", listen=[endpoint])
    sub = session.declare_subscriber("bench/**", cb)
    print("ready", flush=True)
    done.wait(timeout=120)
    sub.undeclare()
    session.close()
    Path(out).write_text(json.dumps(lat))


def child_pub(endpoint: str, rate_msgs: float, n: int) -> None:
    import zenoh

    from twin.bus import open_session

    session = open_session("client", connect=[endpoint])
    pubs = [session.declare_publisher(f"bench/{name}", congestion_control=zenoh.CongestionControl.DROP)
            for name in INSTRUMENTS]
    payloads = [_block_bytes(i, INSTRUMENTS[i % 7]) for i in range(14)]
    time.sleep(1.0)
    t0 = time.monotonic()
    for i in range(n):
        target = t0 + i / rate_msgs
        while time.monotonic() < target:
            pass
        pubs[i % 7].put(struct.pack("<q", time.monotonic_ns()) + payloads[i % 14])
    time.sleep(0.5)
    session.close()


def latency(rate_msgs: float, n: int) -> dict:
    ep = free_loopback_endpoint()
    out = tempfile.mktemp(suffix=".json")
    sub = subprocess.Popen([sys.executable, __file__, "_sub", ep, str(n), out], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert sub.stdout.readline().strip() == "ready"
    subprocess.run([sys.executable, __file__, "_pub", ep, str(rate_msgs), str(n)], check=True, cwd=ROOT)
    sub.wait(timeout=180)
    lat = np.array(json.loads(Path(out).read_text()))
    return {"msgs_per_s": rate_msgs, "mb_per_s": rate_msgs * 61.5e3 / 1e6, "received": int(lat.size), "sent": n,
            "median_ms": float(np.median(lat)), "p99_ms": float(np.percentile(lat, 99))}


def mcap_throughput(total_mb: float = 300.0) -> dict:
    from recordings.block_schema import decode
    from recordings.mcap_file import Recording, RecordingWriter, run_metadata

    one = len(_block_bytes(0, INSTRUMENTS[0]))
    n = int(total_mb * 1e6 / one)
    # every message its own block (times consistent with log times), encoded up front:
    # this measures the file, not the encoder
    v = np.random.default_rng(0).standard_normal((2560, 3))
    from recordings.block_schema import Block, encode

    msgs = [(INSTRUMENTS[i % 7], encode(Block(INSTRUMENTS[i % 7], "bench", i // 7, (i // 7) * 2560, (i // 7) * 0.1,
                                             25600.0, ("X", "Y", "Z"), ("N", "N", "N"), v, np.zeros(v.shape, bool))))
            for i in range(n)]
    path = Path(tempfile.mkdtemp()) / "bench.mcap"
    t = time.perf_counter()
    with RecordingWriter(path, {"vtrack.run": run_metadata("bench", "vtrack1", "simulated", 0)}) as w:
        for i, (name, data) in enumerate(msgs):
            w.write(name, data, (i // 7) * 100_000_000, {"channels": "X,Y,Z", "units": "N,N,N", "rate_hz": "25600.0"})
    t_w = time.perf_counter() - t
    size = path.stat().st_size
    t = time.perf_counter()
    nbytes = 0
    with Recording(path) as r:
        for _t, _lt, data in r.messages():
            nbytes += decode(data).values.nbytes
    t_r = time.perf_counter() - t
    t = time.perf_counter()
    with Recording(path) as r:
        tt, v, _ = r.read("wheel1/dynamometer", 10.0, 20.0)
    t_range = time.perf_counter() - t
    path.unlink()
    return {"file_mb": size / 1e6, "write_mb_s": size / 1e6 / t_w, "read_decode_mb_s": size / 1e6 / t_r,
            "range_read_s": t_range, "range_samples": int(tt.size)}


def live(duration: float) -> dict:
    from solver_bridge.rolling import RollingRun
    from twin.config import load_config

    cfg = load_config(None)
    rr = RollingRun(cfg.rolling_inputs(), duration_s=duration)
    it = rr.blocks(duration, 5120)
    next(it)  # compile; from the second block on, like the run's streaming figure
    t = time.perf_counter()
    for _ in it:
        pass
    bare = (duration - 0.1) / (time.perf_counter() - t)
    res = {"bare_rtf": bare}
    for label, slow in (("run", None), ("run_slow_subscriber", 0.05)):
        # the run is the hub (router); the subscriber is a client of it, as a viewer on
        # the lab network would be
        tmp = Path(tempfile.mkdtemp())
        ep = free_loopback_endpoint()
        cmd = [sys.executable, "-c", "import resource, sys; from twin.cli import main; rc = main(sys.argv[1:]); "
               "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); sys.exit(rc)",
               "run", "--duration", str(duration), "--record", str(tmp / "r.mcap"), "--listen", ep, "--json"]
        run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        probe = subprocess.Popen([sys.executable, str(ROOT / "tests" / "bus_probe.py"), ep, "vtrack1", str(slow or 0.0),
                                  "client"], stdout=subprocess.PIPE, text=True, cwd=ROOT,
                                 env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert probe.stdout.readline().strip() == "ready"
        out, err = run.communicate(timeout=600)
        probe.terminate()
        stats = json.loads(probe.communicate(timeout=60)[0].strip().splitlines()[-1])
        stats.pop("_order", None)
        s = json.loads(out)
        res[label] = {"streaming_rtf": s["streaming_real_time_factor"], "setup_s": s["setup_s"],
                      "maxrss_mb": int(err.strip().splitlines()[-1]) / 1024,
                      "recorded_messages": s["recording"]["messages"],
                      "subscriber_messages": sum(v["messages"] for v in stats.values())}
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    lat1 = latency(70.0, 700)
    lat50 = latency(3500.0, 14000)
    mc = mcap_throughput()
    lv = live(args.duration)
    ovh = 1 - lv["run"]["streaming_rtf"] / lv["bare_rtf"]
    lines = [
        "## Bus and recording (issue 5)",
        "",
        f"Command: `.venv/bin/python bench/bus.py --duration {args.duration:g}` on {platform.machine()} (2 cores), "
        f"Python {platform.python_version()}.",
        "",
        "| what | value | target |",
        "|---|---|---|",
    ]
    for lab, l in (("rig rate", lat1), ("50x rig rate", lat50)):
        lines.append(f"| zenoh latency across processes, {lab} ({l['msgs_per_s']:.0f} msg/s, {l['mb_per_s']:.1f} MB/s), "
                     f"median / p99 | {l['median_ms']:.2f} / {l['p99_ms']:.2f} ms ({l['received']}/{l['sent']} received) | "
                     f"{'p99 <= 1 ms' if lab == 'rig rate' else '-'} |")
    lines += [
        f"| MCAP write (rig format, {mc['file_mb']:.0f} MB) | {mc['write_mb_s']:.0f} MB/s | >= 300 MB/s |",
        f"| MCAP read + decode to numpy | {mc['read_decode_mb_s']:.0f} MB/s | - |",
        f"| time-range read (10 s of one instrument out of {mc['file_mb']:.0f} MB) | {mc['range_read_s'] * 1000:.0f} ms "
        f"({mc['range_samples']} samples) | - |",
        f"| bare solver (in-process blocks) | {lv['bare_rtf']:.2f}x real time | - |",
        f"| `vtrack run` end to end (solver process, sensors, bus, MCAP), streaming | {lv['run']['streaming_rtf']:.2f}x "
        f"(overhead {100 * ovh:.0f} %; solver set-up {lv['run']['setup_s']:.1f} s before the first block) | "
        "overhead < 20 % |",
        f"| the same with a slow subscriber (50 ms per block) | {lv['run_slow_subscriber']['streaming_rtf']:.2f}x, "
        f"run process max RSS {lv['run_slow_subscriber']['maxrss_mb']:.0f} MB (without: {lv['run']['maxrss_mb']:.0f} MB); "
        f"subscriber got {lv['run_slow_subscriber']['subscriber_messages']} of "
        f"{lv['run_slow_subscriber']['recorded_messages']} blocks, the recording all | - |",
        "",
    ]
    from benchmarks_md import publish

    publish(lines)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "_sub":
        child_sub(sys.argv[2], int(sys.argv[3]), sys.argv[4])
    elif len(sys.argv) > 1 and sys.argv[1] == "_pub":
        child_pub(sys.argv[2], float(sys.argv[3]), int(sys.argv[4]))
    else:
        main()
