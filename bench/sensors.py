"""Virtual-instrument benchmark: throughput of the whole sensor chain, and what the
dynamometer and its inertia compensation make of the contact force, per 1/3-octave band.

Run: ``.venv/bin/python bench/sensors.py --sim /work/notes/sim4s.npz`` (a ``vtrack simulate
--duration 4`` output; without ``--sim`` it simulates ``--duration`` seconds of the
nominal condition first). One core, BLAS pinned to one thread. It prints and writes to
the "Virtual instruments" section of BENCHMARKS.md:

- the compensated minus the true contact force, wheel 1, X/Y/Z, per 1/3-octave band
  from 100 Hz to 8 kHz, at 25.6 and 51.2 kHz DAQ, for the filter at its design point
  (the twin's own axle) and for four rig estimates off it (axle frequencies x0.98 and
  x1.02, damping 0.01 and 0.04 for the twin's 0.02); bands where the true force does
  not clear the compensated channel's noise floor by 10 dB are marked ``n``;
- the compensated channel's noise gain per band (its noise floor over the raw
  dynamometer's, both from the instruments run on a rig at rest);
- the raw dynamometer against the contact force, the axle-box accelerometers against
  the wheel's acceleration;
- every channel's first sample against its level 10 ms later;
- streaming block by block against the whole run (bit for bit), and the throughput of
  all instruments of both wheels fed in 0.1 s blocks (best of 3), compensation off/on.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CENTRES = [100.0 * 10 ** (i / 10) for i in range(20)]  # 100 Hz ... 8 kHz, base-ten third octaves
NOMINAL = ["100", "125", "160", "200", "250", "315", "400", "500", "630", "800", "1k", "1.25k", "1.6k", "2k",
           "2.5k", "3.15k", "4k", "5k", "6.3k", "8k"]
EDGES = [(c * 10 ** -0.05, c * 10 ** 0.05) for c in CENTRES]


def band_levels(x: np.ndarray, fs: float) -> np.ndarray:
    """1/3-octave band levels (dB re 1 unit^2) from a Welch PSD at 5 Hz resolution."""
    from scipy.signal import welch

    f, p = welch(x - x.mean(), fs, nperseg=int(fs / 5))
    df = f[1] - f[0]
    return np.array([10 * np.log10(np.sum(p[(f >= lo) & (f < hi)]) * df + 1e-300) for lo, hi in EDGES])


def _per_sample(sig: dict) -> dict:
    n = len(sig["t"])
    return {k: v for k, v in sig.items() if np.ndim(v) and len(v) == n}


def _with(cfg, rate: float, **dyn):
    return dataclasses.replace(cfg, daq=dataclasses.replace(cfg.daq, sample_rate_hz=rate),
                               dynamometer=dataclasses.replace(cfg.dynamometer, **dyn))


def _run(cfg, sig: dict) -> tuple[float, dict]:
    ins = cfg.instruments()
    return ins.rate, {b.instrument: b for b in ins.process(sig)}


def _throughput(cfg, sig, block_s=0.1, repeats=3):
    per = _per_sample(sig)
    n = len(sig["t"])
    fs = float(sig["fs"])
    step = int(round(block_s * fs))
    best = np.inf
    for _ in range(repeats):
        ins = cfg.instruments()
        ins.process({k: v[:step] for k, v in per.items()})  # compile / warm
        ins = cfg.instruments()
        t = time.perf_counter()
        for a in range(0, n, step):
            ins.process({k: v[a:a + step] for k, v in per.items()})
        best = min(best, time.perf_counter() - t)
    return (n / fs) / best, best


def _streaming_identical(cfg, sig) -> bool:
    per = _per_sample(sig)
    n = len(sig["t"])
    whole = {b.instrument: b for b in cfg.instruments().process(per)}
    rng = np.random.default_rng(7)
    cuts = np.unique(np.concatenate([[0, n], rng.integers(1, n, 60), np.arange(0, n, 5120)]))
    ins = cfg.instruments()
    parts: dict[str, list] = {}
    for a, z in zip(cuts[:-1], cuts[1:]):
        for b in ins.process({k: v[a:z] for k, v in per.items()}):
            parts.setdefault(b.instrument, []).append((b.values, b.clipped))
    return all(np.array_equal(whole[k].values, np.concatenate([v for v, _ in p])) and
               np.array_equal(whole[k].clipped, np.concatenate([c for _, c in p])) for k, p in parts.items())


def _row(label: str, values, marks=None) -> str:
    cells = [f"{v:+.1f}" + ("n" if marks is not None and marks[i] else "") for i, v in enumerate(values)]
    return f"| {label} | " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim", help="a `vtrack simulate` output (.npz) to use instead of simulating")
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--no-publish", action="store_true", help="print only, leave BENCHMARKS.md alone")
    args = ap.parse_args()
    from twin.config import load_config

    cfg = load_config(None)
    if args.sim:
        with np.load(args.sim) as z:
            sig = {k: z[k] for k in z.files}
        command = f".venv/bin/python bench/sensors.py --sim {args.sim}"
    else:
        from solver_bridge.rolling import simulate

        sig = simulate(cfg.rolling_inputs(), args.duration).arrays
        command = f".venv/bin/python bench/sensors.py --duration {args.duration:g}"
    fs = float(sig["fs"])
    duration = len(sig["t"]) / fs
    cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, output_rate_hz=fs))
    per = _per_sample(sig)
    quiet = {k: (np.zeros_like(v) if v.dtype.kind == "f" and v.ndim == 2 else v) for k, v in per.items()}
    w = cfg.wheel
    from sensors.dynamometer import axle_model

    point = axle_model(w)  # the filter's design point: the twin's own wheel
    hz = point.axle_hz
    variants = [("design point", {}),
                ("f_axle x0.98", {"comp_axle_bending_hz": 0.98 * hz[0], "comp_axle_lateral_hz": 0.98 * hz[1]}),
                ("f_axle x1.02", {"comp_axle_bending_hz": 1.02 * hz[0], "comp_axle_lateral_hz": 1.02 * hz[1]}),
                ("damping 0.01", {"comp_axle_damping_ratio": 0.01}),
                ("damping 0.04", {"comp_axle_damping_ratio": 0.04})]
    if point.modes:
        variants += [("f_modes x0.98", {"comp_wheel_mode_scale": 0.98}), ("f_modes x1.02", {"comp_wheel_mode_scale": 1.02}),
                     ("rigid-wheel filter", {"comp_wheel_modes": False})]
    truth = {ax: band_levels(sig["w1_contact_force"][:, ax], fs) for ax in range(3)}
    lines = ["## Virtual instruments (issues 4, 18)", "",
             f"Command: `{command}` ({duration:g} s nominal run, `vtrack simulate --duration {duration:g}`) on "
             f"{platform.machine()}, one core, Python {platform.python_version()}. Band levels: Welch PSD at 5 Hz "
             "resolution summed over base-ten 1/3-octave bands; differences in dB, wheel 1. Filter at its design point: "
             f"the twin's own wheel model (`axle_model`): mass {point.mass_below_kg:g} kg, axle {hz[0]:.0f} / {hz[1]:.0f} / "
             f"{hz[2]:.0f} Hz (x / y / z, the wheel on its axle against a clamped box), damping {point.damping_ratio:.3g}; "
             + (", ".join(f"hub-riding mode {m.mass_kg:g} kg at {m.frequency_hz:.0f} Hz on a clamped hub, along "
                          f"({m.direction[0]:.2f}, {m.direction[1]:.2f}, {m.direction[2]:.2f})" for m in point.modes)
                if point.modes else "a rigid wheel")
             + ". Off it: the axle's frequencies or damping as a modal test might give them, the hub modes' frequencies "
             "scaled, and the rigid-wheel filter of before; `n`: the true force is less than 10 dB above the compensated "
             "channel's noise floor in that band.", ""]
    head = "| | " + " | ".join(NOMINAL) + " |"
    sep = "|---|" + "---|" * len(NOMINAL)
    summary: dict = {}
    noisy_at: dict = {}
    raw = {}
    for rate in (25600.0, 51200.0):
        _, qb = _run(_with(cfg, rate, compensation=True), quiet)
        rate_out, rb = _run(_with(cfg, rate, compensation=True), per)
        floor_raw = {ax: band_levels(qb["wheel1/dynamometer"].values[:, ax], rate_out) for ax in range(3)}
        floor = {ax: band_levels(qb["wheel1/dynamometer_compensated"].values[:, ax], rate_out) for ax in range(3)}
        raw[rate] = {ax: band_levels(rb["wheel1/dynamometer"].values[:, ax], rate_out) - truth[ax] for ax in range(3)}
        noisy = {ax: truth[ax] < floor[ax] + 10.0 for ax in range(3)}
        noisy_at[rate] = noisy
        lines += [f"### Compensated minus true contact force, {rate / 1000:g} kHz DAQ", "", head, sep]
        delay = None
        for label, over in variants:
            c = _with(cfg, rate, compensation=True, **over)
            ins = c.instruments()
            blocks = {b.instrument: b for b in ins.process(per)}
            if delay is None:
                delay = [ins.comp.delay_s(f) for f in (100.0, 1000.0, 5000.0, 8000.0)]
            for ax in range(3):
                e = band_levels(blocks["wheel1/dynamometer_compensated"].values[:, ax], rate_out) - truth[ax]
                lines.append(_row(f"{'XYZ'[ax]} {label}", e, noisy[ax]))
                ok = ~noisy[ax]
                summary[(rate, label, ax)] = (np.abs(e[ok]).max(), [NOMINAL[i] for i in np.flatnonzero(ok & (np.abs(e) > 2.0))])
        lines += ["", "Noise floor of the compensated channel over the raw dynamometer's (noise gain, dB; "
                  "dynamometer 0.02 N and axle-box 0.03 m/s^2 rms white noise floors):", "", head, sep]
        for ax in range(3):
            lines.append(_row(f"{'XYZ'[ax]} noise gain", floor[ax] - floor_raw[ax]))
        lines += ["", f"Delay of the compensated force ({rate / 1000:g} kHz): "
                  + ", ".join(f"{d * 1e6:.0f} us at {f:g} Hz" for d, f in zip(delay, (100, 1000, 5000, 8000)))
                  + " (measured from the whole discrete path's phase).", ""]
        for ax in range(3):
            worst, bad = summary[(rate, "design point", ax)]
            print(f"{rate / 1000:g} kHz {'XYZ'[ax]} design point: worst |error| {worst:.2f} dB; bands over 2 dB: {bad}")
        for label, _ in variants[1:]:
            print(f"{rate / 1000:g} kHz {label}: " + "; ".join(
                f"{'XYZ'[ax]} worst {summary[(rate, label, ax)][0]:.1f} dB over 2 dB in {summary[(rate, label, ax)][1]}"
                for ax in range(3)))
    # what the tables say
    design = max(summary[(r, "design point", ax)][0] for r in (25600.0, 51200.0) for ax in range(3))
    off = {label: max(summary[(r, label, ax)][0] for r in (25600.0, 51200.0) for ax in range(3)) for label, _ in variants[1:]}
    broken = [f"{label}: {'XYZ'[ax]} {', '.join(summary[(r, label, ax)][1])} Hz at {r / 1000:g} kHz"
              for label, _ in variants[1:] for r in (25600.0, 51200.0) for ax in range(3) if summary[(r, label, ax)][1]]
    from sensors.dynamometer import HUB_MODE_REGULARISATION, hub_mode_conditioning

    nlist = "; ".join(f"{r / 1000:g} kHz: " + ", ".join(f"{'XYZ'[ax]} from {NOMINAL[int(np.argmax(noisy_at[r][ax]))]}"
                                                         for ax in range(3) if noisy_at[r][ax].any())
                      for r in (25600.0, 51200.0))
    null = ""
    if point.modes:
        fg = np.linspace(500.0, 10000.0, 9501)
        smin = hub_mode_conditioning(point.modes, fg)
        given = fg[smin < HUB_MODE_REGULARISATION]
    if point.modes and smin.min() >= 3 * HUB_MODE_REGULARISATION:
        null = (f"- The hub-riding mode{'s' if len(point.modes) > 1 else ''}: the filter inverts "
                f"{'their' if len(point.modes) > 1 else 'its'} equations with the contact force eliminated "
                f"(`hub_mode_matrix`, `hub_mode_conditioning`); on this wheel no direction is given up (the scaled matrix's smallest singular "
                f"value {20 * np.log10(smin.min()):.0f} dB at least). With two modes on the hub whose reactions can "
                "cancel (a wheel whose 1-diameter mode also reacted on the hub: 4.1 kHz, one direction in the y-z "
                "plane), the contact force there does not reach the axle at all and the filter gives it up "
                "(`tests/test_sensors.py::test_modal_filter_against_the_solvers_wheel_model`).")
    elif point.modes:
        null = (f"- The hub-riding modes: the filter inverts their equations with the contact force eliminated "
                f"(`hub_mode_matrix`); where two modes' reactions on the hub cancel, the contact force along one direction "
                f"does not reach the axle at all: on this wheel at {fg[np.argmin(smin)]:.0f} Hz "
                f"({20 * np.log10(smin.min()):.0f} dB of its static share). The filter gives that direction up where it "
                f"falls under {20 * np.log10(HUB_MODE_REGULARISATION):.0f} dB"
                + (f" ({given.min():.0f}-{given.max():.0f} Hz)" if given.size else "")
                + ": nothing built on the dynamometer and the box can recover it there, and the exact inverse would "
                "amplify the noise floor without bound.")
    lines += ["### Reading the compensation tables", "",
              f"- At its design point the compensated force is within {design:.1f} dB of the contact force in every band "
              "where it clears its noise floor, at both rates, the wheel-on-box resonances (1.25k/1.6k bands in X and Z, "
              "where the raw reading is up to 18 dB high; about 2 kHz in Y) and the hub-riding wheel modes included; "
              "the rigid-wheel filter (last rows) misses the hub-riding modes' rim inertia.",
              "- Off its design point: " + "; ".join(f"{k} worst {v:.1f} dB" for k, v in off.items()) + ". Over 2 dB: "
              + ("; ".join(broken) if broken else "none") + ". The error sits at the wheel-on-box resonances: there the "
              "contact force is a few per cent of the dynamometer force (the rest is the wheel's inertia), and its level "
              "is set by the axle's damping and frequency as the filter assumes them. No signal measured in running "
              "carries them (the axle-box accelerometers see the box, which the dynamometer force already fixes), so no "
              "estimator built on the dynamometer and the ABA can do better than the modal test it is given.",
              null,
              f"- `n` bands ({nlist}): the contact force there is under 10 dB above the compensated channel's noise "
              "floor, and the errors are that noise. The floor is the dynamometer's 0.02 N floor times the estimator's "
              "gain, (f / f_axle)^2 high above the axle mode (the noise-gain tables), plus the ABA's 0.03 m/s^2 floor "
              "times the wheel's mass (+14 dB at low frequency), while the lateral contact force up there is small. "
              "That gain is the physics: high above the axle "
              "mode the wheel's acceleration is visible only as the force it puts through the stiff axle, "
              "(f / f_axle)^2 times smaller; a filter can only trade the force for less noise there.", ""]
    # the raw reading and the accelerometers (25.6 kHz)
    rate = 25600.0
    rate_out, rb = _run(_with(cfg, rate, compensation=True), per)
    lines += ["### The raw reading (25.6 kHz DAQ)", "", "Dynamometer minus contact force:", "", head, sep]
    for ax in range(3):
        lines.append(_row(f"{'XYZ'[ax]} raw", raw[rate][ax]))
    below1k = np.array(CENTRES) < 1000.0
    hi = (np.array(CENTRES) >= 2500.0)
    aba = {ax: band_levels(rb["wheel1/axlebox"].values[:, ax], rate_out) for ax in range(3)}
    wheel = {ax: band_levels(sig["w1_wheel_accel"][:, ax], fs) for ax in range(3)}
    centre = {ax: band_levels(sig["w1_wheel_centre_accel"][:, ax], fs) for ax in range(3)}
    lines += ["", "Axle-box accelerometer reading minus the wheel's acceleration (tread point / wheel centre):", "",
              head, sep]
    for ax in range(3):
        lines.append(_row(f"{'XYZ'[ax]} ABA - tread", aba[ax] - wheel[ax]))
        lines.append(_row(f"{'XYZ'[ax]} ABA - centre", aba[ax] - centre[ax]))
    above2k = np.array(CENTRES) >= 2000.0
    facts = []
    for ax in range(3):
        r = raw[rate][ax]
        facts.append(f"{'XYZ'[ax]}: raw mean {r[below1k].mean():+.1f} dB (mean |.| {np.abs(r[below1k]).mean():.1f}) below 1 kHz, "
                     f"bands over 3 dB below 1 kHz: {[f'{NOMINAL[i]} {r[i]:+.1f}' for i in np.flatnonzero(below1k & (np.abs(r) > 3))]}; "
                     f"mean {r[hi].mean():+.1f} dB over 2.5-8 kHz; ABA under the tread by {-(aba[ax] - wheel[ax])[above2k].mean():.1f} dB "
                     f"on average above 2 kHz (least {-(aba[ax] - wheel[ax])[above2k].max():.1f}), under the centre by "
                     f"{-(aba[ax] - centre[ax])[above2k].mean():.1f} (least {-(aba[ax] - centre[ax])[above2k].max():.1f})")
    mb = w.box_mass_kg  # axle box and guiding block: one body on the guides and the suspension
    M = w.wheel_mass_kg + mb
    f_pole = np.sqrt(w.guide_stiffness_n_per_m / M) / (2 * np.pi)
    f_zero = np.sqrt(w.guide_stiffness_n_per_m / mb) / (2 * np.pi)
    f_sus = np.sqrt(w.suspension_stiffness_n_per_m / M) / (2 * np.pi)
    f_wb = [np.sqrt(point.stiffness_n_per_m(a) * (1 / point.mass_below_kg + 1 / mb)) / (2 * np.pi) for a in range(3)]
    t800 = [20 * np.log10(1 / abs(1 - (800.0 / f) ** 2)) for f in f_wb]
    facts.append(
        "The physics of the raw reading below 1 kHz: with the axle rigid, F_dyn / F_contact = "
        "(k - m_box w^2) / (k - (m_box + m_wheel) w^2) for the assembly on its spring k to the main beam "
        f"(m_box {mb:.1f} kg: the axle box and the guiding block). In X and Y that spring is the guiding shafts "
        f"({w.guide_stiffness_n_per_m:.3g} N/m, an estimate): a pole at {f_pole:.0f} Hz (the whole assembly on the "
        f"guides) and a zero at {f_zero:.0f} Hz (the box alone on them), both in the 100 Hz band, beside P2. In Z it is "
        f"the primary suspension ({w.suspension_stiffness_n_per_m:.3g} N/m, {f_sus:.0f} Hz), so from 100 Hz the ratio "
        f"is the mass share m_box / (m_box + m_wheel) = {20 * np.log10(mb / M):+.1f} dB. Towards 1 kHz every axis "
        "rises to its wheel-on-box resonance (the wheel on its axle against the free box: "
        + " / ".join(f"{f:.0f}" for f in f_wb) + " Hz in x / y / z): 1 / (1 - (f / f_wb)^2) is "
        + " / ".join(f"{t:+.1f}" for t in t800) + " dB at 800 Hz, the +4 dB of the 800 Hz bands. "
        "The rig's own dynamometer carries the same physics; the compensation removes it (tables above).")
    lines += [""] + [f"- {x}" for x in facts] + [""]
    print("\n".join(facts))
    # first samples: the literal check, and the start-up transient itself (a DAQ switched
    # on 20 ms into the run against one running since t = 0, noise floors off)
    from sensors.sensor_set import default_sensor_set

    lines += ["### First samples (25.6 kHz DAQ, compensation on)", "",
              "Level: the mean reading over 10-11 ms. Start-up error: a DAQ switched on 20 ms into the run minus one "
              "running since t = 0, at the same instants (noise floors off, so it is the filters' start-up alone: "
              "every state starts at the first sample's steady state, which a running signal's past is not quite); "
              "settled: samples until it stays under 1 % of the channel's rms. Before issue 18 the start was the "
              "whole level: W1_DYN_Z read 11, 357, 2146, 4886, 5169 N in its first five samples and settled after "
              "4.3 ms, the compensated Z swung to +-58 kN.", "",
              "The physics: what the channel measures at the simulation rate (the force through the axle for the "
              "dynamometer, the contact force for the compensated channel) at the first instant and over 10-11 ms: "
              "where it moves by more than 1 % in those 10 ms (the P2 swing), the first sample is judged against it "
              "at the same instant.", "",
              "| channel | first sample | level 10 ms later | physics at 0 / 10 ms | first within 1 % of | start-up error "
              "| channel rms | settled after |",
              "|---|---|---|---|---|---|---|---|"]
    quiet_set = default_sensor_set()
    quiet_set = dataclasses.replace(quiet_set, daq=dataclasses.replace(cfg.daq, sample_rate_hz=rate), sensors=tuple(
        dataclasses.replace(x, calibration=dataclasses.replace(x.calibration, noise_v_rms=0.0)) for x in quiet_set.sensors))
    c_on = _with(cfg, rate, compensation=True)
    n0 = int(round(0.02 * fs))
    dec = int(round(fs / rate))
    ref = {b.instrument: b for b in c_on.instruments(quiet_set).process(per)}
    late = {b.instrument: b for b in c_on.instruments(quiet_set).process({k: v[n0:] for k, v in per.items()})}
    n10 = int(0.010 * rate_out)
    n11 = int(0.011 * rate_out)
    dc_ok, settle_max = True, (0, "")
    for name, b in rb.items():
        for i, ch in enumerate(b.channels):
            x = b.values[:, i]
            level = float(x[n10:n11].mean())
            rms = float(np.std(ref[name].values[:, i]))
            d = late[name].values[:, i] - ref[name].values[n0 // dec:, i]
            over = np.flatnonzero(np.abs(d[:400]) > 0.01 * rms)
            settled = int(over.max()) + 1 if over.size else 0
            if settled > settle_max[0]:
                settle_max = (settled, ch)
            dc = abs(level) > 3 * rms  # a static level the check applies to (forces); accelerations are zero-mean
            phys = "-"
            verdict = "zero-mean"
            if dc:
                k = int(name[5])
                truth_sig = sig[f"w{k}_contact_force"][:, i]
                if "compensated" not in name:
                    truth_sig = truth_sig - w.wheel_mass_kg * sig[f"w{k}_wheel_centre_accel"][:, i]
                p0, p10 = float(truth_sig[0]), float(truth_sig[int(0.010 * fs):int(0.011 * fs)].mean())
                phys = f"{p0:.4g} / {p10:.4g}"
                if abs(x[0] - level) <= 0.01 * abs(level):
                    verdict = "level: yes"
                elif abs(p0 - p10) > 0.01 * abs(p10):  # the rig moved: judge against the physics at that instant
                    ok = abs(x[0] - p0) <= 0.01 * abs(p0)
                    verdict = f"physics at 0: {'yes' if ok else 'NO'} ({100 * abs(x[0] - p0) / abs(p0):.1f} %)"
                    dc_ok &= ok
                else:
                    verdict = "level: NO"
                    dc_ok = False
            lines.append(f"| {ch} | {x[0]:.4g} | {level:.4g} | {phys} | {verdict} | "
                         f"{d[0]:+.3g} | {rms:.3g} | {settled} ({settled / rate_out * 1e3:.2f} ms) |")
    lines += ["", "A compensated channel's first sample cannot know the wheel's motion relative to the box before "
              "the recording began (its filters start at the first sample's steady state); within its FIR memory "
              "(about 4 ms) it converges on the running estimate (start-up error, settled columns).", "",
              f"Every channel with a static level starts within 1 % of its level 10 ms later, or of the physics at "
              "that instant where the physics itself moved: "
              f"{'yes' if dc_ok else 'NO'}; the longest start-up: {settle_max[0]} samples "
              f"({settle_max[0] / rate_out * 1e3:.2f} ms, {settle_max[1]}).", ""]
    print("static channels start within 1 %:", dc_ok, "longest start-up", settle_max)
    # streaming and throughput
    ident = {r: _streaming_identical(_with(cfg, r, compensation=True), sig) for r in (25600.0, 51200.0)}
    print("streaming bit-identical:", ident)
    rows = []
    for r in (25600.0, 51200.0):
        for comp in (False, True):
            rtf, wall = _throughput(_with(cfg, r, compensation=comp), sig)
            rows.append((r, comp, rtf, wall))
            print(f"{r / 1000:g} kHz compensation {'on' if comp else 'off'}: {rtf:.0f}x real time")
    lines += ["", "### Streaming and throughput", "",
              f"Block by block (random cuts and 0.1 s blocks) against the whole run, all instruments, compensation on: "
              + ", ".join(f"{'bit-identical' if v else 'DIFFERENT'} at {r / 1000:g} kHz" for r, v in ident.items()) + ".",
              "", "All instruments of both wheels (15 channels, anti-alias filter, decimation, noise floor, 24-bit ADC; "
              "with compensation 6 more), fed in 0.1 s blocks, best of 3 (load average "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores while it ran: a loaded machine reads slower):", "",
              "| DAQ rate | compensation | wall per simulated second | real-time factor | target |", "|---|---|---|---|---|"]
    for r, comp, rtf, wall in rows:
        lines.append(f"| {r / 1000:g} kHz | {'on' if comp else 'off'} | {1000 * wall / duration:.1f} ms | {rtf:.0f}x | >= 100x |")
    lines.append("")
    if args.no_publish:
        print("\n".join(lines))
    else:
        sys.path.insert(0, str(ROOT / "bench"))
        from benchmarks_md import publish

        publish(lines)


if __name__ == "__main__":
    main()
