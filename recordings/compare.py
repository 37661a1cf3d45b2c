"""Side-by-side comparison of two rig recordings (simulation vs measurement, or two
simulations): per instrument and axis the time signals, Welch PSDs, the pass-by
spectrum at the rail sensor, and 1/3-octave band levels with their difference and a
95 % confidence interval - the rig paper's style of comparison, to 10 kHz.

Alignment: by the wheel's position on the ring when both recordings carry
``wheel1/position`` (the rig's time origin is arbitrary, its position is not), else by
time. Band levels: Welch PSD (Hann, 50 % overlap) summed over the band; the interval
treats each band level as a chi-square estimate with 2 K N degrees of freedom (K
segments, N bins in the band) and the two recordings as independent, so it is the
F-distribution interval of their ratio.
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal, stats

from recordings.mcap_file import Recording, RecordingError

F_LO, F_HI = 100.0, 10000.0


def third_octave_bands(f_lo: float = F_LO, f_hi: float = F_HI) -> list[tuple[float, float, float]]:
    """(lower, centre, upper) of the base-10 1/3-octave bands with centres in [f_lo, f_hi]."""
    out = []
    for n in range(-20, 60):
        fc = 1000.0 * 10 ** (n / 10)
        if f_lo <= fc * 1.0001 and fc <= f_hi * 1.0001:
            out.append((fc / 10 ** 0.05, fc, fc * 10 ** 0.05))
    return out


_NOMINAL = (1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0, 5.0, 6.3, 8.0)


def nominal_centre_hz(fc: float) -> float:
    """The nominal (preferred-number) centre of a 1/3-octave band, as band centres are
    labelled (IEC 61260: 125, 250, 630 Hz for the exact 125.9, 251.2, 631.0 Hz)."""
    dec = math.floor(math.log10(fc) + 1e-9)
    mant = fc / 10**dec
    best = min(_NOMINAL + (10.0,), key=lambda m: abs(math.log10(m) - math.log10(mant)))
    return round(best * 10**dec, 6)


def band_label(fc: float) -> str:
    """``125``, ``1.6k``, ``10k``: a band centre's nominal value for axis labels and text."""
    f = nominal_centre_hz(fc)
    return f"{f / 1000:g}k" if f >= 1000 else f"{f:g}"


@dataclass
class Series:
    t: NDArray[np.float64]
    v: NDArray[np.float64]
    rate: float
    channels: tuple[str, ...]
    units: tuple[str, ...]


SpansOf = Callable[[str], NDArray[np.float64]]
"""The sleeper spans (m, ring order) of the rig a recording's configuration TOML
describes - for recordings older than the ``ring_spans_m`` key; the twin's configuration
layer knows how to read one (:func:`twin.config.spans_from_toml`), this room only
receives the function."""


def ring_spans(rec: Recording, spans_of: SpansOf | None = None) -> NDArray[np.float64] | None:
    """The ring's sleeper spans (m, ring order) a recording states: its ``vtrack.rig``
    ``ring_spans_m``, else its configuration read by ``spans_of``; None when it states
    neither (a measured file imported without a rig layout)."""
    rig = rec.metadata.get("vtrack.rig", {})
    if rig.get("ring_spans_m"):
        try:
            spans = np.asarray(json.loads(rig["ring_spans_m"]), float)
        except (ValueError, TypeError):
            raise RecordingError(f"{rec.path}: vtrack.rig ring_spans_m is not a JSON list of spans in m") from None
        if spans.ndim != 1 or spans.size < 2 or not np.all(np.isfinite(spans)) or np.any(spans <= 0):
            raise RecordingError(f"{rec.path}: vtrack.rig ring_spans_m must list at least two positive spans in m")
        return spans
    if rig.get("config_toml") and spans_of is not None:
        return np.asarray(spans_of(rig["config_toml"]), float)
    return None


def _unwrapped_position(rec: Recording, spans_of: SpansOf | None) -> tuple[NDArray, NDArray] | None:
    """(times, arc unwrapped over laps, m) of wheel 1; None without positions or
    without the ring's length (a lap count alone does not give a distance)."""
    if "wheel1/position" not in rec.instruments:
        return None
    spans = ring_spans(rec, spans_of)
    if spans is None:
        return None
    t, v, _ = rec.read("wheel1/position")
    info = rec.instruments["wheel1/position"]
    circ = float(np.sum(spans))
    i_arc = info.channels.index("arc") if "arc" in info.channels else 0
    i_lap = info.channels.index("lap") if "lap" in info.channels else 2
    return t, v[:, i_arc] + v[:, i_lap] * circ


def alignment(a: Recording, b: Recording, spans_of: SpansOf | None = None) -> tuple[float, str]:
    """Time shift to add to B's times so that B lines up with A, and how it was found
    (``spans_of``: the rig's ring from a recording's configuration, for the lap length)."""
    pa, pb = _unwrapped_position(a, spans_of), _unwrapped_position(b, spans_of)
    if pa is None or pb is None:
        has_pos = "wheel1/position" in a.instruments and "wheel1/position" in b.instruments
        return 0.0, "time (a recording does not state the ring's spans)" if has_pos else "time"
    ta, sa = pa
    tb, sb = pb
    if np.any(np.diff(sb) <= 0) or not (sb[0] <= sa[0] <= sb[-1] or sa[0] <= sb[0] <= sa[-1]):
        return 0.0, "time (positions do not overlap)"
    if sb[0] <= sa[0]:
        return float(ta[0] - np.interp(sa[0], sb, tb)), "wheel position"
    return float(np.interp(sb[0], sa, ta) - tb[0]), "wheel position"


def _welch(x: NDArray, fs: float) -> tuple[NDArray, NDArray, int]:
    nper = int(min(len(x), max(256, 2 ** round(math.log2(fs / 12.5)))))
    f, p = signal.welch(x - x.mean(), fs, nperseg=nper, noverlap=nper // 2, axis=0)
    k = max(1, (len(x) - nper) // (nper // 2) + 1)
    return f, p, k


def band_table(fa: NDArray, pa: NDArray, ka: int, pb: NDArray, kb: int) -> list[dict[str, float]]:
    df = fa[1] - fa[0]
    rows = []
    for lo, fc, hi in third_octave_bands():
        s = (fa >= lo) & (fa < hi)
        nb = int(s.sum())
        if nb == 0:
            continue
        la = 10 * np.log10(np.sum(pa[s]) * df + 1e-300)
        lb = 10 * np.log10(np.sum(pb[s]) * df + 1e-300)
        nu_a, nu_b = 2 * ka * nb, 2 * kb * nb
        # B/A ratio of two chi-square estimates: F(nu_b, nu_a)
        lo_q, hi_q = stats.f.ppf([0.025, 0.975], nu_b, nu_a)
        d = lb - la
        rows.append({"f_centre_hz": fc, "f_nominal_hz": nominal_centre_hz(fc), "level_a_db": la, "level_b_db": lb, "diff_db": d,
                     "ci95_lo_db": d - 10 * np.log10(hi_q), "ci95_hi_db": d - 10 * np.log10(lo_q)})
    return rows


def compare(path_a: str | Path, path_b: str | Path, out_dir: str | Path, window: str = "full",
            plots: bool = True, spans_of: SpansOf | None = None) -> dict[str, Any]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    a, b = Recording(path_a), Recording(path_b)
    shift, how = alignment(a, b, spans_of)
    common = sorted(set(a.instruments) & set(b.instruments))
    common = [c for c in common if not c.endswith("/position")]
    summary: dict[str, Any] = {"a": str(path_a), "b": str(path_b), "alignment": how, "shift_b_s": shift,
                               "window": window, "instruments": {}}
    figs = []
    for inst in common:
        ta, va, _ = a.read(inst)
        tb, vb, _ = b.read(inst)
        tb = tb + shift
        rate = a.instruments[inst].rate_hz
        if b.instruments[inst].rate_hz != rate:
            summary["instruments"][inst] = {"skipped": "different sample rates"}
            continue
        lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
        if hi - lo < 0.1:
            summary["instruments"][inst] = {"skipped": "less than 0.1 s overlap"}
            continue
        ma = (ta >= lo - 1e-9) & (ta <= hi + 1e-9)
        mb = (tb >= lo - 1e-9) & (tb <= hi + 1e-9)
        n = min(ma.sum(), mb.sum())
        xa, xb, tt = va[ma][:n], vb[mb][:n], ta[ma][:n]
        pass_note = None
        if window == "pass-by" and inst.startswith("track/"):
            xa, xb, tt, pass_note = _passby(a, inst, tt, xa, xb, spans_of)
            n = xa.shape[0]
        chans = a.instruments[inst].channels
        units = a.instruments[inst].units
        entry: dict[str, Any] = {"rate_hz": rate, "overlap_s": float(n / rate), "axes": {}}
        if pass_note:
            entry["pass_by"] = pass_note
        spec = []
        for j, ch in enumerate(chans):
            fa, pa, ka = _welch(xa[:, j], rate)
            _fb, pb, kb = _welch(xb[:, j], rate)
            rows = band_table(fa, pa, ka, pb, kb)
            big = max(rows, key=lambda r: abs(r["diff_db"])) if rows else None
            entry["axes"][ch] = {
                "unit": units[j] if j < len(units) else "",
                "mean_a": float(xa[:, j].mean()), "mean_b": float(xb[:, j].mean()),
                "rms_a": float(xa[:, j].std()), "rms_b": float(xb[:, j].std()),
                "bands": rows, "largest_band_diff": big,
            }
            spec.append((fa, pa, pb))
        summary["instruments"][inst] = entry
        if plots:
            figs.append(_plot(out, inst, chans, units, tt, xa, xb, spec, entry))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    _index(out, summary, figs)
    a.close()
    b.close()
    return summary


def _passby(rec: Recording, inst: str, t: NDArray, xa: NDArray, xb: NDArray, spans_of: SpansOf | None):  # noqa: ANN202
    """The samples of A and B (and their times) inside the pass-by windows of A's wheels
    over the sensor sleeper, with a note on what was used."""
    from sensors.instruments import passby_windows

    if "wheel1/position" not in rec.instruments:
        return xa, xb, t, "no positions: full window used"
    spans = ring_spans(rec, spans_of)
    if spans is None:
        return xa, xb, t, "the recording does not state the ring's spans: full window used"
    sl = int(inst.split("/")[1][1:])
    arc = float(np.sum(spans[: sl - 1]))
    wins = []
    for k in (1, 2):  # either wheel passing the sensor sleeper
        if f"wheel{k}/position" not in rec.instruments:
            continue
        tp, vp, _ = rec.read(f"wheel{k}/position")
        pos = np.interp(t, tp, vp[:, 0])
        wins += passby_windows(pos, arc, float(spans[sl - 1]), float(spans.sum()))
    # a window cut by the start or end of the record is not a pass-by
    wins = [(a0, e0) for a0, e0 in wins if a0 > 0 and e0 < len(t)]
    if not wins:
        return xa, xb, t, "no wheel passes the sensor: full window used"
    idx = np.concatenate([np.arange(s, e) for s, e in wins])
    return xa[idx], xb[idx], t[idx], f"{len(wins)} pass-by window(s), one span centred on sleeper {sl}"


def _plot(out: Path, inst: str, chans, units, t, xa, xb, spec, entry) -> str:  # noqa: ANN001
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nc = len(chans)
    fig, axs = plt.subplots(nc, 3, figsize=(15, 3.2 * nc), squeeze=False)
    for j, ch in enumerate(chans):
        k = slice(0, min(len(t), int(0.05 * len(t)) + 512))
        axs[j, 0].plot(t[k], xa[k, j], lw=0.7, label="A")
        axs[j, 0].plot(t[k], xb[k, j], lw=0.7, label="B", alpha=0.8)
        axs[j, 0].set_title(f"{ch} [{units[j] if j < len(units) else ''}]")
        axs[j, 0].set_xlabel("time [s]")
        f, pa, pb = spec[j]
        axs[j, 1].semilogy(f, pa, lw=0.7, label="A")
        axs[j, 1].semilogy(f, pb, lw=0.7, label="B", alpha=0.8)
        axs[j, 1].set_xlim(0, 10000)
        axs[j, 1].set_xlabel("frequency [Hz]")
        axs[j, 1].set_title("PSD (Welch)")
        rows = entry["axes"][ch]["bands"]
        fc = [r["f_centre_hz"] for r in rows]
        d = np.array([r["diff_db"] for r in rows])
        lo = d - np.array([r["ci95_lo_db"] for r in rows])
        hi = np.array([r["ci95_hi_db"] for r in rows]) - d
        axs[j, 2].errorbar(fc, d, yerr=[lo, hi], fmt="o", ms=3)
        axs[j, 2].axhline(0, color="k", lw=0.7)
        axs[j, 2].set_xscale("log")
        axs[j, 2].set_title("B - A, 1/3-octave bands [dB] (95 %)")
        axs[j, 2].set_xlabel("band centre [Hz]")
    axs[0, 0].legend()
    fig.suptitle(inst)
    fig.tight_layout()
    name = inst.replace("/", "_") + ".png"
    fig.savefig(out / name, dpi=90)
    plt.close(fig)
    return name


def _index(out: Path, summary: dict[str, Any], figs: list[str]) -> None:
    rows = []
    for inst, e in summary["instruments"].items():
        for ch, ax in e.get("axes", {}).items():
            big = ax["largest_band_diff"]
            if big:
                rows.append(f"<tr><td>{html.escape(inst)}</td><td>{html.escape(ch)}</td>"
                            f"<td>{big['f_nominal_hz']:g}</td><td>{big['diff_db']:+.1f}</td>"
                            f"<td>[{big['ci95_lo_db']:+.1f}, {big['ci95_hi_db']:+.1f}]</td>"
                            f"<td>{ax['mean_a']:.4g} / {ax['mean_b']:.4g}</td></tr>")
    body = "".join(f'<h2>{html.escape(f[:-4])}</h2><img src="{html.escape(f)}" style="max-width:100%">' for f in figs)
    (out / "index.html").write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>vtrack compare</title></head><body>"
        f"<h1>A: {html.escape(summary['a'])}<br>B: {html.escape(summary['b'])}</h1>"
        f"<p>alignment: {html.escape(summary['alignment'])} (B shifted by {summary['shift_b_s']:.6f} s); "
        f"window: {html.escape(summary['window'])}</p>"
        "<table border=1 cellpadding=3><tr><th>instrument</th><th>axis</th><th>largest band diff at [Hz, nominal centre]</th>"
        "<th>B-A [dB]</th><th>95 %</th><th>mean A / B</th></tr>" + "".join(rows) + "</table>" + body + "</body></html>")
