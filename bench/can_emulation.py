"""CAN emulation benchmark (issue 7): frames per second sustained per interface.

Run: ``.venv/bin/python bench/can_emulation.py`` (as root for the udp_multicast part: it creates a
private network namespace with loopback alone up, so no frame leaves the machine).
Sends the nominal rig's five sensors as CAN FD frames (``--fast``: as fast as the loop
goes) from a 4 s recording and counts what a receiver decodes. Writes the "CAN emulation
(issue 7)" section of BENCHMARKS.md.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
VTRACK = [sys.executable, "-m", "twin.cli"]


def main() -> None:
    from twin.simulated_recording import record_simulation
    from sensors.can_emulator import run_emulation
    from twin.config import load_config

    d = Path(tempfile.mkdtemp(prefix="vtrack-can-"))
    src = d / "src.mcap"
    record_simulation(load_config(None), 4.0, src, "can")
    rows = []
    # virtual (in-process python-can bus), FD frames at 6.4 kHz sensor rate, sent as fast as possible
    t = time.perf_counter()
    s = run_emulation(src, "virtual", "bench", True, 6400.0, 1e6, 5e6, None, realtime=False)
    rows.append(("virtual (in process, no receiver; recording read, decimation and DBC included)", s["frames"],
                 time.perf_counter() - t, None))
    if os.geteuid() == 0:
        ns = f"vtrack-bench-{uuid.uuid4().hex[:6]}"
        subprocess.run(["ip", "netns", "add", ns], check=True)
        try:
            ex = ["ip", "netns", "exec", ns]
            subprocess.run([*ex, "ip", "link", "set", "lo", "up"], check=True)
            subprocess.run([*ex, "ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
            dbc = d / "s.dbc"
            subprocess.run([*VTRACK, "can", "--dbc", str(dbc), "--fd"], check=True, cwd=ROOT, capture_output=True)
            for fast in (True, False):
                rx = subprocess.Popen([*ex, sys.executable, str(ROOT / "tests" / "can_receiver.py"), str(dbc),
                                       "udp_multicast", "239.74.163.2", "fd"], stdout=subprocess.PIPE, text=True,
                                      cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
                assert rx.stdout.readline().strip() == "ready"
                t = time.perf_counter()
                r = subprocess.run([*ex, *VTRACK, "can", "--source", str(src), "--interface", "udp_multicast",
                                    "--channel", "239.74.163.2", "--fd", "--bitrate", "1e6", "--data-bitrate", "5e6",
                                    "--rate", "6400", "--json", *(["--fast"] if fast else [])],
                                   capture_output=True, text=True, cwd=ROOT, check=True)
                wall = json.loads(r.stdout)["wall_s"]
                sent = json.loads(r.stdout)["frames"]
                got = json.loads(rx.communicate(timeout=120)[0].strip().splitlines()[-1])
                n = sum(len(m["counter"]) for m in got["messages"].values())
                rows.append((f"udp_multicast across processes ({'as fast as possible' if fast else 'sensor timing'})",
                             sent, wall, n))
        finally:
            subprocess.run(["ip", "netns", "del", ns])
    lines = ["## CAN emulation (issue 7)", "",
             f"Command: `.venv/bin/python bench/can_emulation.py` (root) on {platform.machine()} (2 cores), Python "
             f"{platform.python_version()}. Five three-axis sensors, CAN FD 64-byte frames (ten samples each) at a "
             "6.4 kHz sensor rate (load 54 % of a 1/5 Mbit/s FD bus), 4 s of the nominal rig.", "",
             "| interface | frames sent | send wall time | frames/s | received and decoded |", "|---|---|---|---|---|"]
    for name, sent, wall, n in rows:
        got = "-" if n is None else f"{n} ({100 * n / sent:.1f} %)"
        lines.append(f"| {name} | {sent} | {wall:.2f} s | {sent / wall:.0f} | {got} |")
    lines.append("")
    from benchmarks_md import publish

    publish(lines)


if __name__ == "__main__":
    main()
