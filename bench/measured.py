"""Measured-data benchmark (issue 6): import and replay throughput, compare time.

Run: ``.venv/bin/python bench/measured.py [--duration 60]``. Simulates ``--duration`` s
of the nominal rig into a recording (in-process), exports it to CSV, TDMS, MDF4 and a
BLF CAN log, times the import of each (MB/s of source file, x real time), the replay at
full speed (messages/s, x real time) and at ``--speed 1`` over 5 s (inter-message gap
error as a subscriber process sees it: median, p99, max), and ``vtrack compare`` of two
such recordings. Writes the "Measured data (issue 6)" section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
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



def _timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: {r.stderr}")
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    from recordings.mcap_file import Recording
    from twin.simulated_recording import record_simulation
    from twin.config import load_config

    d = Path(tempfile.mkdtemp(prefix="vtrack-bench-"))
    cfg = load_config(None)
    t = time.perf_counter()
    record_simulation(cfg, args.duration, d / "a.mcap", "a")
    t_sim_a = time.perf_counter() - t
    hi = dataclasses.replace(cfg, condition=dataclasses.replace(cfg.condition, preload_n=4950.0))
    record_simulation(hi, args.duration, d / "b.mcap", "b")
    mcap_mb = (d / "a.mcap").stat().st_size / 1e6
    rows = []
    for ext in ("csv", "tdms", "mf4", "blf"):
        src = d / f"a.{ext}"
        t_exp = _timed([*VTRACK, "export", str(d / "a.mcap"), "--out", str(src)])
        size = src.stat().st_size / 1e6
        t_imp = _timed([*VTRACK, "import", str(src), "--out", str(d / f"back_{ext}.mcap")])
        rows.append((ext, size, t_exp, t_imp))
    # replay, full speed (lossless, a router of its own, nobody listening)
    t_rp = _timed([*VTRACK, "replay", str(d / "a.mcap"), "--speed", "1000", "--listen", free_loopback_endpoint(),
                   "--json"])
    with Recording(d / "a.mcap") as r:
        n_msgs = sum(i.n_messages for i in r.instruments.values())
    # replay at speed 1 of the first 5 s, gaps as a subscriber process sees them (many runs: replay_timing.py)
    from replay_timing import replay_gap_errors

    short = d / "short.mcap"
    record_simulation(cfg, 5.0, short, "short")
    err, _gaps, _summary = replay_gap_errors(short)
    t_cmp = _timed([*VTRACK, "compare", str(d / "a.mcap"), str(d / "b.mcap"), "--out", str(d / "cmp")])
    lines = [
        "## Measured data (issue 6)",
        "",
        f"Command: `.venv/bin/python bench/measured.py --duration {args.duration:g}` on {platform.machine()} (2 cores), "
        f"Python {platform.python_version()}. A {args.duration:g} s simulated recording ({mcap_mb:.0f} MB MCAP, 7 "
        f"instruments at 25.6 kHz; simulated in {t_sim_a:.0f} s) exported and re-imported; times are whole CLI calls "
        "(interpreter start included).",
        "",
        "| what | file | time | throughput | x real time |",
        "|---|---|---|---|---|",
    ]
    for ext, size, t_exp, t_imp in rows:
        lines.append(f"| import {ext.upper()} | {size:.0f} MB | {t_imp:.1f} s | {size / t_imp:.0f} MB/s | "
                     f"{args.duration / t_imp:.0f}x |")
    for ext, size, t_exp, _t in rows:
        lines.append(f"| export {ext.upper()} | {size:.0f} MB | {t_exp:.1f} s | {size / t_exp:.0f} MB/s | "
                     f"{args.duration / t_exp:.0f}x |")
    lines += [
        f"| replay at full speed | {mcap_mb:.0f} MB | {t_rp:.1f} s | {mcap_mb / t_rp:.0f} MB/s, {n_msgs / t_rp:.0f} msg/s | "
        f"{args.duration / t_rp:.0f}x |",
        f"| `vtrack compare` of two {args.duration:g} s recordings (5 instruments x 3 axes, PNG + JSON + HTML) | - | "
        f"{t_cmp:.1f} s | - | - |",
        "",
        f"Replay at `--speed 1` (5 s, {err.size + 1} messages, subscriber in another process): inter-message gap error "
        f"median {np.median(err):.3f} ms, p99 {np.percentile(err, 99):.3f} ms, max {err.max():.3f} ms (target: within "
        "1 ms).",
        "",
    ]
    from benchmarks_md import publish

    publish(lines)


if __name__ == "__main__":
    main()
