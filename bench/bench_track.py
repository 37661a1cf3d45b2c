"""Track-model benchmarks: assembly, a 1,000-point FRF, modes to 10 kHz (cold and cached).

Run: ``.venv/bin/python bench/bench_track.py`` (writes the figures into BENCHMARKS.md).
Targets (issue 2): FRF of 1,000 points <= 10 s; modes to 10 kHz <= 60 s; a second call
served from the configuration-hash cache.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    os.environ["VTRACK_CACHE"] = tempfile.mkdtemp(prefix="vtrack-bench-")
    from solver_bridge.frf import hammer
    from solver_bridge.modes import track_modes
    from solver_bridge.track_model import assemble
    from solver_bridge.track_parameters import TrackParameters

    p = TrackParameters()
    t = time.perf_counter()
    model = assemble(p)
    t_asm = time.perf_counter() - t

    rows = []
    for d in ("z", "y", "x"):
        model._cache.clear()
        t = time.perf_counter()
        res = hammer(model, d, n_freq=1000, describe=False)
        rows.append((d, time.perf_counter() - t, len(res.peaks)))

    t = time.perf_counter()
    table = track_modes(model, 10000.0)
    t_modes = time.perf_counter() - t
    t = time.perf_counter()
    table2 = track_modes(assemble(p), 10000.0)
    t_cached = time.perf_counter() - t
    assert len(table2.frequencies_hz) == len(table.frequencies_hz)

    lines = [
        "## Track model (issue 2)",
        "",
        f"Command: `.venv/bin/python bench/bench_track.py` on {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; model of {model.ndof} DOF ({model.mesh.n_rail_nodes} rail nodes, "
        f"{p.layout.n_sleepers} sleepers).",
        "",
        "| what | time | target |",
        "|---|---|---|",
        f"| assembly | {t_asm:.2f} s | - |",
    ]
    for d, dt, npk in rows:
        lines.append(f"| hammer FRF {d}, 1,000 points (100 Hz-10 kHz) | {dt:.2f} s | <= 10 s |")
    lines += [
        f"| modes to 10 kHz, cold ({len(table.frequencies_hz)} modes) | {t_modes:.1f} s | <= 60 s |",
        f"| modes to 10 kHz, second call (cache) | {t_cached:.2f} s | fast |",
        f"| ratio cold/cached modes | {t_modes / max(t_cached, 1e-9):.0f}x | - |",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    bm = ROOT / "BENCHMARKS.md"
    old = bm.read_text() if bm.exists() else "# vtrack benchmarks\n\nFigures measured on the project's CI-class machine; each section names its command.\n\n"
    start = old.find("## Track model (issue 2)")
    if start >= 0:
        end = old.find("\n## ", start + 5)
        old = old[:start] + (old[end + 1:] if end >= 0 else "")
    bm.write_text(old.rstrip() + "\n\n" + text)


if __name__ == "__main__":
    main()
