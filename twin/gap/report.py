"""The diagnosis as files: ``gap.json``, PNG figures and an ``index.html`` that shows
them on one page (heat maps of the gap, instrument x band, before and after; band
spectra overlaid; the forces along the ring; the ranking table)."""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from recordings.compare import band_label
from twin.gap.diagnosis import ACCEPT_RULE, Z_SIGNIFICANT, Diagnosis
from solver_bridge.effects import LIBRARY
from twin.gap.features import BAND_CENTRES_HZ, N_SECTORS, SLEEPER_AXES, SLEEPER_BANDS_HZ


def _plt():  # noqa: ANN202
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _heatmap(path: Path, d: Diagnosis, gap: np.ndarray, z: np.ndarray | None, title: str) -> None:
    plt = _plt()
    u = d.layout.unflat(gap)
    fig, ax = plt.subplots(figsize=(11, 5.5))
    m = u["bands"]
    lim = max(3.0, float(np.nanpercentile(np.abs(m), 98)))
    im = ax.imshow(m, aspect="auto", cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
    if z is not None:
        zz = d.layout.unflat(z)["bands"]
        yy, xx = np.nonzero(np.abs(zz) > Z_SIGNIFICANT)
        ax.plot(xx, yy, "k.", ms=3, label=f"|z| > {Z_SIGNIFICANT:g} (held-out)")
        ax.legend(loc="upper right", fontsize=7)
    ax.set_yticks(range(len(d.layout.channels)), d.layout.channels, fontsize=7)
    ax.set_xticks(range(len(BAND_CENTRES_HZ)), [band_label(f) for f in BAND_CENTRES_HZ], fontsize=7, rotation=45)
    ax.set_xlabel("1/3-octave band centre [Hz]")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="measured - twin [dB]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _spectra(path: Path, d: Diagnosis) -> None:
    plt = _plt()
    lay = d.layout
    pick = [c for c in lay.channels if c.endswith(("dynamometer/Z", "dynamometer/Y", "axlebox/Z")) and "wheel1" in c]
    pick += [c for c in lay.channels if c.startswith("track/")][-2:]
    um, ut = lay.unflat(d.measured_features), lay.unflat(d.twin_features)
    ua = lay.unflat(d.twin_after_features) if d.twin_after_features is not None else None
    fig, axs = plt.subplots(len(pick), 1, figsize=(8, 2.0 * len(pick)), sharex=True)
    for ax, ch in zip(np.atleast_1d(axs), pick):
        i = lay.channels.index(ch)
        ax.semilogx(BAND_CENTRES_HZ, um["bands"][i], "k-o", ms=3, lw=1.2, label="measured")
        ax.semilogx(BAND_CENTRES_HZ, ut["bands"][i], "C0-", lw=1.0, label="twin")
        if ua is not None:
            ax.semilogx(BAND_CENTRES_HZ, ua["bands"][i], "C3--", lw=1.0, label="twin + effects")
        ax.set_ylabel("dB", fontsize=8)
        ax.set_title(ch, fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    np.atleast_1d(axs)[0].legend(fontsize=7)
    np.atleast_1d(axs)[-1].set_xlabel("1/3-octave band centre [Hz]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ring(path: Path, d: Diagnosis) -> None:
    plt = _plt()
    lay = d.layout
    um, ut = lay.unflat(d.measured_features), lay.unflat(d.twin_features)
    ua = lay.unflat(d.twin_after_features) if d.twin_after_features is not None else None
    sec = (np.arange(N_SECTORS) + 0.5) * 100 / N_SECTORS
    fig, axs = plt.subplots(2, 1, figsize=(9, 6))
    for ch in lay.ring_channels:
        if not ch.endswith("/Y"):
            continue
        i = lay.ring_channels.index(ch)
        axs[0].plot(sec, um["ring"][i], "-o", ms=3, label=f"{ch} measured")
        axs[0].plot(sec, ut["ring"][i], "--", label=f"{ch} twin")
        if ua is not None:
            axs[0].plot(sec, ua["ring"][i], ":", label=f"{ch} twin + effects")
    axs[0].set_xlabel("position on the ring [sleeper]")
    axs[0].set_ylabel("mean lateral force [N]")
    axs[0].legend(fontsize=6)
    zs = passed_sleeper_z(d)
    for j, ((lo, hi), ax) in enumerate(zip(SLEEPER_BANDS_HZ, SLEEPER_AXES)):
        n_passed = int(np.isfinite(zs[j]).sum())
        axs[1].plot(np.arange(1, lay.n_sleepers + 1), zs[j], ".-", ms=4,
                    label=f"F{ax.lower()} {lo / 1e3:g}-{hi / 1e3:g} kHz ({n_passed} sleepers passed)")
    axs[1].axhline(Z_SIGNIFICANT, color="k", lw=0.5)
    axs[1].axhline(-Z_SIGNIFICANT, color="k", lw=0.5)
    axs[1].set_xlim(0.5, lay.n_sleepers + 0.5)
    axs[1].set_xlabel("sleeper (only those a wheel passed in the held-out half)")
    axs[1].set_ylabel("held-out gap z (before)")
    axs[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def passed_sleeper_z(d: Diagnosis) -> np.ndarray:
    """The held-out sleeper-by-sleeper z (band x sleeper), NaN at the sleepers no wheel
    passed in the held-out half: the diagnosis scores those as 0 (no evidence), which a
    plot must not show as a gap of zero."""
    lay = d.layout
    nb = len(SLEEPER_BANDS_HZ)
    zs = lay.unflat(d.z_before_held)["sleeper"].reshape(nb, -1).astype(float)
    passed = np.isfinite(lay.unflat(d.measured_features)["sleeper"].reshape(nb, -1))
    if d.held_ok is not None:
        passed &= lay.unflat(d.held_ok.astype(float))["sleeper"].reshape(nb, -1) > 0
    return np.where(passed, zs, np.nan)


def write_report(d: Diagnosis, out: Path, measured: str, config: str, effects: list[str]) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    _heatmap(out / "gap_before.png", d, d.gap_db_before, d.z_before_held, "gap before (twin baseline)")
    if d.gap_db_after is not None:
        _heatmap(out / "gap_after.png", d, d.gap_db_after, d.z_after_held,
                 "gap after: twin + " + ", ".join(c.name for c in d.selected))
    _spectra(out / "spectra.png", d)
    _ring(out / "ring.png", d)
    lay = d.layout
    ub = lay.unflat(d.gap_db_before)
    summary = d.summary()
    summary.update({
        "measured": measured, "config": config, "effects_tested": effects,
        "bands_hz": [float(f) for f in BAND_CENTRES_HZ], "channels": lay.channels,
        "gap_db_before": np.round(ub["bands"], 3).tolist(),
        "gap_db_after": None if d.gap_db_after is None else np.round(lay.unflat(d.gap_db_after)["bands"], 3).tolist(),
        "z_held_out_before": np.round(lay.unflat(d.z_before_held)["bands"], 3).tolist(),
        "z_held_out_after": None if d.z_after_held is None else np.round(lay.unflat(d.z_after_held)["bands"], 3).tolist(),
        "library": {n: {"brief_item": e.brief_item, "kind": e.kind, "where": e.where,
                        "parameters": [{"name": p.name, "unit": p.unit, "lo": p.lo, "hi": p.hi} for p in e.parameters]}
                    for n, e in LIBRARY.items()},
    })
    tmp = out / "gap.json.part"
    tmp.write_text(json.dumps(summary, indent=1, default=float))
    tmp.replace(out / "gap.json")
    rows = "".join(
        f"<tr><td>{html.escape(c.name)}</td><td>{c.brief_item}</td><td>"
        + ", ".join(f"{k} = {v:.4g} &plusmn; {c.uncertainty.get(k, float('nan')):.2g}" for k, v in c.params.items())
        + f"</td><td>{c.chi2_held_before:.0f} &rarr; {c.chi2_held_after:.0f}</td><td>{c.penalty:.1f}</td>"
        f"<td><b>{c.score:.1f}</b></td></tr>" for c in d.ranking)
    verdict = f"<b>{html.escape(d.statement or 'no candidate explains a significant gap')}</b>"
    verdict += "".join(
        f"<br>{html.escape(c.verdict)} by <b>{html.escape(c.name)}</b>: "
        f"{100 * (c.share_in_footprint or 0.0):.0f} % of the held-out gap removed where it acts "
        f"({c.footprint_cells} cells), {100 * (c.residual_in_footprint or 0.0):.0f} % of them still significant"
        + "".join(f"; {html.escape(x)}" for x in c.at_edge) for c in d.selected)
    verdict += "".join(f"<br>{html.escape(c.verdict)} ({html.escape(c.name)})" for c in d.rejected)
    verdict += f"<br><small>rule: {html.escape(ACCEPT_RULE)}</small>"
    shrink = "" if d.shrinkage_held is None else f"<p>held-out gap shrinkage: <b>{100 * d.shrinkage_held:.0f} %</b> " \
        "(chi-square over the cells significant before, re-simulated with the fitted effects)</p>"
    keych = [c for c in lay.channels if c in ("wheel1/dynamometer/Z", "wheel1/dynamometer/Y", "wheel1/axlebox/Z")
             or (c.startswith("track/") and c.endswith(("/Y", "/Z")))]
    crow = []
    for b in d.characteristic:
        if "error" in b:
            crow.append(f"<tr><td>{html.escape(b['band'])}</td><td colspan='{len(keych)}'>{html.escape(b['error'])}</td></tr>")
            continue
        cells = []
        for c in keych:
            e = b["channels"].get(c)
            if e is None:
                cells.append("<td></td>")
                continue
            aft = f" &rarr; {e['gap_after_db']:+.1f}" if "gap_after_db" in e else ""
            cells.append(f"<td>{e['gap_db']:+.1f} &plusmn; {e['se_db']:.1f}{aft}</td>")
        crow.append(f"<tr><td>{html.escape(b['band'])} ({b['f_lo_hz']:.0f}-{b['f_hi_hz']:.0f} Hz)</td>{''.join(cells)}</tr>")
    ctable = ("<table><tr><th>band</th>" + "".join(f"<th>{html.escape(c)}</th>" for c in keych) + "</tr>"
              + "".join(crow) + "</table>") if crow else "<p>not computed</p>"
    li = lambda xs: "".join(f"<li>{html.escape(x)}</li>" for x in xs) or "<li>none</li>"  # noqa: E731
    after = '<img src="gap_after.png">' if d.gap_db_after is not None else ""
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>vtrack gap: {html.escape(measured)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:auto}} td,th{{padding:2px 8px;border-bottom:1px solid #ddd}}
img{{max-width:100%}}</style></head><body>
<h1>Sim-to-real gap: {html.escape(measured)}</h1>
<p>twin: {html.escape(config)}, baseline {html.escape(d.baseline)} ({"the configured twin as `vtrack run` streams it" if d.baseline == "twin" else "the published-model view: dynamometer = contact force, axle box rigid with the axle"}); effects tested: {html.escape(', '.join(effects))}; {summary['twin_runs']} twin runs,
{summary['timing_s']['total_s']:.0f} s</p>
<p>{verdict}</p>{shrink}
<h2>Checks before fitting (the condition read from the data, the instruments' health)</h2><ul>{li([f.message for f in d.findings] or ["none: the data's static load and speed are the file's, every channel alive"])}</ul>
<h2>Where (held-out half, |z| &gt; {d.z_report:.2f}: a family-wise 5 % over the cells)</h2><ul>{li(d.where)}</ul>
<h2>Unexplained after the selected effects</h2><ul>{li(d.unexplained)}</ul>
<h2>Ranking (fit on half A, scored on half B)</h2>
<p>Each effect and the reported gap it comes from (its item number): vtrack's <code>docs/effects.md</code>.</p>
<table><tr><th>effect</th><th>gap item (docs/effects.md)</th><th>fitted parameters</th><th>held-out chi-square</th><th>penalty</th>
<th>score</th></tr>{rows}</table>
<h2>Characteristic bands of the model (measured - twin, dB; &rarr; after the effects)</h2>{ctable}
<h2>Gap heat maps</h2><img src="gap_before.png">{after}
<h2>Band spectra</h2><img src="spectra.png">
<h2>Along the ring</h2><img src="ring.png">
</body></html>"""
    (out / "index.html").write_text(page)
    return summary
