"""Rolling-simulation benchmark: real-time factor, peak memory, and the spectra plots.

Run: ``.venv/bin/python bench/rolling.py [--duration 4]`` (one core: the kernel is
single-threaded; numpy/BLAS threads are pinned to 1). Writes ``bench/out/rolling_*.png``
and the "Rolling simulation (issue 3)" section of BENCHMARKS.md.
Target (issue 3): real-time factor >= 10 for the default configuration (two wheels,
three directions, 10 kHz bandwidth); peak memory <= 2 GB.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=4.0)
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.signal import welch

    from solver_bridge.rolling import RollingRun, simulate
    from twin.config import load_config

    cfg = load_config(None)
    # cold: build the modal basis in a child process with an empty cache (time, memory)
    import json
    import subprocess
    import tempfile

    cache = tempfile.mkdtemp(prefix="vtrack-bench-")
    os.environ["VTRACK_CACHE"] = cache
    child = (
        "import json, resource, time; from twin.config import load_config; from solver_bridge.rolling import RollingRun;"
        "t = time.perf_counter(); r = RollingRun(load_config(None).rolling_inputs());"
        "print(json.dumps({'s': time.perf_counter() - t, 'mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))"
    )
    cold = json.loads(subprocess.run([sys.executable, "-c", child], cwd=ROOT, capture_output=True, text=True,
                                     check=True).stdout.strip().splitlines()[-1])
    t = time.perf_counter()
    res = simulate(cfg.rolling_inputs(), 0.05)  # loads the modal basis from the cache, compiles
    t_prep = time.perf_counter() - t
    t = time.perf_counter()
    res = simulate(cfg.rolling_inputs(), args.duration)
    # the machine's pace drifts by +-20 % between runs: three runs, the median reported
    rtf = sorted([res.summary["real_time_factor"]]
                 + [simulate(cfg.rolling_inputs(), args.duration).summary["real_time_factor"] for _ in range(2)])
    t_run = time.perf_counter() - t
    s = res.summary
    run = RollingRun(cfg.rolling_inputs())
    f_p2 = run.p2_resonance_hz()
    a = res.arrays
    fs = float(a["fs"])
    out = ROOT / "bench" / "out"
    out.mkdir(parents=True, exist_ok=True)
    f_sp = cfg.condition.speed_m_per_s / (cfg.track.layout.circumference_m / cfg.track.layout.n_sleepers)

    fig, axs = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for c, name in enumerate("xyz"):
        for k in (1, 2):
            x = a[f"w{k}_contact_force"][:, c]
            f, p = welch(x - x.mean(), fs, nperseg=8192)
            axs[c].loglog(f[1:], p[1:], lw=0.8, label=f"wheel {k}")
        axs[c].axvline(f_p2, color="k", ls="--", lw=0.8, label=f"P2 (linear model) {f_p2:.0f} Hz")
        axs[c].axvline(2000, color="r", ls=":", lw=0.8, label="contact-filter drop ~2 kHz")
        axs[c].set_ylabel(f"F{name} PSD [N^2/Hz]")
        axs[c].set_xlim(10, 10000)
    axs[0].legend(fontsize=7)
    axs[-1].set_xlabel("frequency [Hz]")
    fig.suptitle(f"Contact force, nominal condition, {args.duration:g} s")
    fig.tight_layout()
    fig.savefig(out / "rolling_contact_force_psd.png", dpi=120)

    fig, axs = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for c, name in enumerate("xyz"):
        for key, lab in (("w1_wheel_accel", "wheel (tread)"), ("w1_axlebox_accel", "axle box")):
            f, p = welch(a[key][:, c], fs, nperseg=4096)
            axs[c].loglog(f[1:], p[1:], lw=0.8, label=lab)
        for fm, lab in ((1235, "axle bending"), (2337, "0NC/1ND"), (4143, "0NC/2ND"), (8127, "1NC/0ND")):
            axs[c].axvline(fm, color="grey", ls=":", lw=0.7)
        axs[c].set_ylabel(f"a{name} PSD [(m/s2)^2/Hz]")
        axs[c].set_xlim(20, 10000)
    axs[0].legend(fontsize=7)
    axs[-1].set_xlabel("frequency [Hz] (dotted: published wheel modes)")
    fig.tight_layout()
    fig.savefig(out / "rolling_wheel_vs_axlebox.png", dpi=120)

    x = a["w1_contact_force"][:, 2]
    X = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size))) / x.size
    f = np.fft.rfftfreq(x.size, 1 / fs)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(f, X, lw=0.6)
    for h in range(1, 15):
        ax.axvline(h * f_sp, color="r", lw=0.5, alpha=0.5)
    ax.set_xlim(0, 450)
    ax.set_xlabel(f"frequency [Hz] (red: sleeper passing {f_sp:.1f} Hz and harmonics)")
    ax.set_ylabel("|Fz| spectrum [N]")
    fig.tight_layout()
    fig.savefig(out / "rolling_sleeper_passing.png", dpi=120)

    # the option: track modes above a split lumped per contact (solver_bridge.lumping)
    import dataclasses

    def band(x, lo, hi):
        f, p = welch(x - x.mean(), fs, nperseg=8192)
        return 10 * np.log10(p[(f >= lo) & (f < hi)].sum())

    bands = ((100, 600), (600, 2000), (2000, 5000), (5000, 10000))
    lumped_rows = []
    for split_hz in (1000.0, 2000.0):
        lump_inputs = cfg.rolling_inputs()
        lump_inputs = dataclasses.replace(lump_inputs, simulation=dataclasses.replace(lump_inputs.simulation,
                                                                                      lump_above_hz=split_hz))
        simulate(lump_inputs, 0.05)  # builds (and caches) the lumped tables
        lump = simulate(lump_inputs, args.duration)
        lrtf = sorted([lump.summary["real_time_factor"]]
                      + [simulate(lump_inputs, args.duration).summary["real_time_factor"] for _ in range(2)])
        ls = lump.summary
        la = lump.arrays

        def diff(key, c, lo, hi, la=la):
            return band(la[key][:, c], lo, hi) - band(a[key][:, c], lo, hi)

        def row(key, c):
            return " / ".join(f"{diff(key, c, lo, hi):+.1f}" for lo, hi in bands)

        n_p = ls["lumped_oscillators_per_wheel"]
        k_hz = f"{split_hz / 1000:g} kHz"
        lumped_rows += [
            f"| real-time factor, option `lump_above_hz = {split_hz:.0f}` ({ls['track_modes']} exact modes; {n_p} lumped "
            f"oscillators per wheel and bank - shared, and each side of a joint - replace the "
            f"{s['track_modes'] - ls['track_modes']} above {k_hz}) | {lrtf[1]:.2f}x ({lrtf[0]:.2f}-{lrtf[2]:.2f}) | - |",
            f"| split {k_hz}, lumped minus exact in 0.1-0.6 / 0.6-2 / 2-5 / 5-10 kHz: wheel 1 Fz | "
            f"{row('w1_contact_force', 2)} dB | - |",
            f"| the same, wheel 1 Fy | {row('w1_contact_force', 1)} dB | - |",
            f"| the same, wheel 1 Fx | {row('w1_contact_force', 0)} dB | - |",
            f"| the same, wheel 1 acceleration Z | {row('w1_wheel_accel', 2)} dB | - |",
            f"| the same, rail Z at sleeper 75 | {row('rail_accel_s075', 2)} dB | - |",
        ]
    # the option that steps the damped modes (solver_bridge.damped_kernel) and the residual
    # flexibility at the contact: its cost against the default in this run, and how much it
    # changes what rolls (its receptance against the direct solve: tests/test_damped_modes)
    cpl_inputs = cfg.rolling_inputs()
    cpl_inputs = dataclasses.replace(cpl_inputs, simulation=dataclasses.replace(cpl_inputs.simulation,
                                                                                coupled_damping=True))
    t = time.perf_counter()
    simulate(cpl_inputs, 0.05)  # damped modes (cached beside the basis), compile
    t_cpl_prep = time.perf_counter() - t
    cpl = simulate(cpl_inputs, args.duration)
    crtf = sorted([cpl.summary["real_time_factor"]]
                  + [simulate(cpl_inputs, args.duration).summary["real_time_factor"] for _ in range(2)])
    ca = cpl.arrays

    def cdiff(key, c, lo, hi):
        return band(ca[key][:, c], lo, hi) - band(a[key][:, c], lo, hi)

    def crow(key, c):
        return " / ".join(f"{cdiff(key, c, lo, hi):+.1f}" for lo, hi in bands)

    cm = cpl.summary["wheels"][0]["mean_force_n"]
    coupled_rows = [
        f"| real-time factor, option `coupled_damping = true` ({cpl.summary['track_columns']} state columns for the "
        f"{s['track_modes']} modes: two per complex pair; first preparation {t_cpl_prep:.0f} s) | {crtf[1]:.2f}x "
        f"({crtf[0]:.2f}-{crtf[2]:.2f}); the default in this run {rtf[1]:.2f}x: {rtf[1] / crtf[1]:.2f}x the cost | - |",
        f"| coupled minus diagonal in 0.1-0.6 / 0.6-2 / 2-5 / 5-10 kHz: wheel 1 Fz | {crow('w1_contact_force', 2)} dB | - |",
        f"| the same, wheel 1 Fy | {crow('w1_contact_force', 1)} dB | - |",
        f"| the same, wheel 1 Fx | {crow('w1_contact_force', 0)} dB | - |",
        f"| the same, wheel 1 acceleration Z | {crow('w1_wheel_accel', 2)} dB | - |",
        f"| the same, rail Z at sleeper 75 | {crow('rail_accel_s075', 2)} dB | - |",
        f"| coupled, wheel 1 mean force x / y / z | {cm['x']:.0f} / {cm['y']:.0f} / {cm['z']:.0f} N, "
        f"{cpl.summary['contact_unconverged_solves']} unconverged contact solves | - |",
    ]
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    lines = [
        "## Rolling simulation (issue 3)",
        "",
        f"Command: `.venv/bin/python bench/rolling.py --duration {args.duration:g}` on {platform.machine()}, one core "
        f"(numba kernel, BLAS pinned to 1 thread), Python {platform.python_version()}.",
        "",
        "| what | value | target |",
        "|---|---|---|",
        f"| track modes kept / below {cfg.simulation.modal_fmax_hz:.0f} Hz | {s['track_modes']} / {s['track_modes_below_fmax']} | - |",
        f"| integration step | {s['dt_s'] * 1e6:.2f} us (output {fs:.0f} Hz) | - |",
        f"| modal basis, cold (Craig-Bampton modes to {cfg.simulation.modal_fmax_hz:.0f} Hz, one-off, cached) | {cold['s']:.0f} s, peak {cold['mb']:.0f} MB | - |",
        f"| preparation from the cache (basis, compiled kernel) | {t_prep:.1f} s | - |",
        f"| {args.duration:g} s simulated, two wheels, x/y/z | {s['wall_s']:.2f} s wall | - |",
        f"| real-time factor (median of 3 runs; min-max) | {rtf[1]:.2f}x ({rtf[0]:.2f}-{rtf[2]:.2f}) | >= 10x |",
        *lumped_rows,
        *coupled_rows,
        f"| peak memory of the runs (max RSS, basis cached; the coupled option's included) | {peak_mb:.0f} MB | <= 2048 MB |",
        f"| P2 (linear model at the contact) | {f_p2:.0f} Hz | - |",
        "",
        "Plots: `bench/out/rolling_contact_force_psd.png`, `rolling_wheel_vs_axlebox.png`, "
        "`rolling_sleeper_passing.png`.",
        "",
    ]
    from benchmarks_md import publish

    publish(lines)
    print(f"(total wall {t_run:.1f} s)")


if __name__ == "__main__":
    main()
