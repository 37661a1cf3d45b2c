"""Replay timing as a subscriber in another process sees it (issue 6).

Run: ``.venv/bin/python bench/replay_timing.py [--duration 10] [--runs 6]``. Records
``--duration`` s of the nominal twin, then replays it at ``--speed 1`` ``--runs`` times
to ``tests/bus_probe.py`` (a zenoh router in its own process stamping each sample on
arrival), alternating the replay's default with ``--latency-qos`` (idle CPUs held out
of halt, see ``twin.latency_qos``). The gap error is, message by message in
arrival order, the received gap minus the recorded one. The recording's seven
instruments share each block's instant, so a burst of seven 61 KB messages has recorded
gaps of 0 and the gap after it is 100 ms less the burst's drain. Also measured: how late
a 10 ms ``time.sleep`` wakes, with and without the request (the VM's vCPU wake-up).
Writes the section "Replay timing (issue 6)" of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twin.bus import free_loopback_endpoint  # noqa: E402

VTRACK = [sys.executable, "-m", "twin.cli"]



def replay_gap_errors(rec: Path, latency_qos: bool = False) -> tuple[np.ndarray, np.ndarray, dict]:
    """Replay ``rec`` at ``--speed 1`` to a probe process: (|gap error| ms per consecutive
    pair in arrival order, recorded gap s, the replay's summary)."""
    from recordings.mcap_file import Recording

    ep = free_loopback_endpoint()
    probe = subprocess.Popen([sys.executable, str(ROOT / "tests" / "bus_probe.py"), ep, "vtrack1"],
                             stdout=subprocess.PIPE, text=True, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert probe.stdout.readline().strip() == "ready"
    r = subprocess.run([*VTRACK, "replay", str(rec), "--connect", ep, "--lossless", "--json",
                        *(["--latency-qos"] if latency_qos else [])], check=True, capture_output=True, text=True, cwd=ROOT)
    time.sleep(0.5)
    probe.terminate()
    stats = json.loads(probe.communicate(timeout=60)[0].strip().splitlines()[-1])
    order = stats.pop("_order")
    with Recording(rec) as f:
        lts = np.array([lt for _t, lt, _d in f.messages()]) / 1e9
    assert len(order) == len(lts), (len(order), len(lts))
    err = np.abs(np.diff([o[2] for o in order]) - np.diff(lts)) * 1e3
    return err, np.diff(lts), json.loads(r.stdout)


def _sleep_overshoot_ms(n: int = 300) -> np.ndarray:
    o = []
    for _ in range(n):
        t = time.monotonic()
        time.sleep(0.01)
        o.append((time.monotonic() - t - 0.01) * 1e3)
    return np.array(o)


def _stats(x: np.ndarray) -> str:
    return (f"{np.median(x):.3f} / {np.percentile(x, 99):.3f} / {np.percentile(x, 99.9):.3f} / "
            f"{x.max():.3f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=6, help="replays per setting, alternated")
    args = ap.parse_args()
    from twin.simulated_recording import record_simulation
    from twin.config import load_config
    from twin.latency_qos import LatencyQos

    with tempfile.TemporaryDirectory(prefix="vtrack-replay-") as tmp:
        rec = Path(tmp) / "rec.mcap"
        record_simulation(load_config(None), args.duration, rec, "timing")
        res: dict[bool, list] = {True: [], False: []}
        status = ""
        for _ in range(args.runs):
            for qos in (False, True):
                err, rec_gap, summary = replay_gap_errors(rec, qos)
                res[qos].append((err, rec_gap))
                if qos:
                    status = summary["latency_qos"]
    wake_off = _sleep_overshoot_ms()
    with LatencyQos(0) as q:
        wake_on = _sleep_overshoot_ms()
    lines = [
        "## Replay timing (issue 6)",
        "",
        f"Command: `.venv/bin/python bench/replay_timing.py --duration {args.duration:g} --runs {args.runs}` on "
        f"{platform.machine()} (2 vCPUs, Firecracker guest), Python {platform.python_version()}. A "
        f"{args.duration:g} s recording (7 instruments, one 61 KB message each per 0.1 s block) replayed at "
        f"`--speed 1` to a subscriber in another process, {args.runs} times per setting, alternated. Gap error: "
        "|received gap - recorded gap| between consecutive messages in arrival order, ms, "
        "median / p99 / p99.9 / max over all runs.",
        "",
        "| replay | all gaps | the 100 ms gap after a burst | within a burst (recorded 0) | p99 per run | "
        "max per run |",
        "|---|---|---|---|---|---|",
    ]
    for qos in (False, True):
        err = np.concatenate([e for e, _ in res[qos]])
        big = np.concatenate([g > 0.05 for _, g in res[qos]])
        p99s = [np.percentile(e, 99) for e, _ in res[qos]]
        maxs = [e.max() for e, _ in res[qos]]
        name = f"`--latency-qos` (request {status})" if qos else "default"
        lines.append(f"| {name} | {_stats(err)} | {_stats(err[big])} | {_stats(err[~big])} | "
                     f"{min(p99s):.2f}-{max(p99s):.2f} | {min(maxs):.2f}-{max(maxs):.2f} |")
    lines += [
        "",
        f"A 10 ms `time.sleep` wakes late by (ms, median / p99 / p99.9 / max of 300): {_stats(wake_off)} with idle "
        f"vCPUs allowed to halt, {_stats(wake_on)} with the request {q.status}.",
        "",
    ]
    from benchmarks_md import publish

    publish(lines)


if __name__ == "__main__":
    main()
