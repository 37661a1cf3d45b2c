"""Checks a recording passes before any effect is fitted (issue 19, scope 2).

The operating condition read from the data itself - the static wheel load from the
dynamometers' mean Z, the speed from the sleeper-passing line and the position channel's
slope - against the one the file states, and the instruments' health: a dead channel, dropouts (the same value held
for a run of samples), clipping (many samples on the channel's extreme), mains lines (narrow
50/60 Hz harmonics), the dynamometer's static directions (Z carries the load, positive;
X the braking force, against the torque's sign) and one wheel's Z off against the other.

Each check gives a :class:`Finding` with its evidence. A condition the data contradicts
blocks the fit: a twin run at the wrong preload or speed differs from the data
everywhere, and the library would be asked to explain that; the diagnosis reports the
mismatch instead (``blocks_fitting``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twin.config import RigConfig
from twin.gap.record import Record

PRELOAD_TOLERANCE = 0.02  # the twin's mean Fz is the preload to 0.1 %; the rig's static load is set to ~1 %
SPEED_TOLERANCE = 0.01  # the position channel's slope over a 10 s record: to 0.01 %
LINE_TOLERANCE = 0.015  # the sleeper-passing line of a 4 s twin record: to 0.1 %
GAIN_TOLERANCE = 0.02  # one wheel's static Z against the other's
DROPOUT_S = 1e-3  # a held value this long in a channel with noise is a dropout
MAINS_PROMINENCE_DB = 12.0


@dataclass
class Finding:
    """One check's result: ``kind`` (preload, speed, gain, axis, dead, dropout, clipping,
    mains), the channel it concerns, a one-line message and its numbers."""

    kind: str
    channel: str
    message: str
    evidence: dict[str, Any] = field(default_factory=dict)
    blocks_fitting: bool = False

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _stated(rec: Record, cfg: RigConfig, key: str) -> float:
    try:
        return float(rec.condition[key])
    except (KeyError, TypeError, ValueError):
        return float(getattr(cfg.condition, key))


def condition_findings(rec: Record, cfg: RigConfig) -> list[Finding]:
    """Preload and speed read from the data against the stated ones (and one wheel's static
    load against the other's: a gain fault on one dynamometer, not a preload)."""
    out: list[Finding] = []
    preload = _stated(rec, cfg, "preload_n")
    means = {}
    for k in (1, 2):  # a wheel whose Z does not carry the load (swapped, reversed: health_findings) says nothing of it
        m = {a: float(np.mean(rec.channels[f"wheel{k}/dynamometer/{a}"])) for a in "XYZ"
             if f"wheel{k}/dynamometer/{a}" in rec.channels}
        if "Z" in m and m["Z"] > 0 and all(abs(m["Z"]) >= abs(v) for v in m.values()):
            means[k] = m["Z"]
    if means and preload > 0:
        off = {k: m / preload - 1.0 for k, m in means.items()}
        if len(means) == 2 and abs(means[1] / means[2] - 1.0) > GAIN_TOLERANCE:
            odd = max(off, key=lambda k: abs(off[k]))
            out.append(Finding("gain", f"wheel{odd}/dynamometer/Z",
                               f"wheel {odd}'s dynamometer Z reads {means[odd]:.0f} N static against wheel "
                               f"{3 - odd}'s {means[3 - odd]:.0f} N (preload {preload:.0f} N): a gain or calibration "
                               "fault of that channel, not the load", {"mean_n": means, "preload_n": preload}))
        elif all(abs(o) > PRELOAD_TOLERANCE for o in off.values()):
            m = float(np.mean(list(means.values())))
            out.append(Finding("preload", "wheel*/dynamometer/Z",
                               f"the static wheel load in the data is {m:.0f} N ({100 * (m / preload - 1):+.1f} %), "
                               f"the file states {preload:.0f} N: simulate the measured condition "
                               "(--config with that [condition] preload_n); no effect fitted",
                               {"mean_n": means, "preload_n": preload}, blocks_fitting=True))
    speed = _stated(rec, cfg, "speed_m_per_s")
    circ = cfg.track.layout.circumference_m
    lines = sleeper_passing_speeds(rec, cfg, speed)
    if lines and all(abs(v / speed - 1.0) > LINE_TOLERANCE for v in lines.values()):
        v = float(np.mean(list(lines.values())))
        out.append(Finding("speed", "wheel*/dynamometer/Z",
                           f"the sleeper-passing line puts the speed at {v:.3f} m/s ({100 * (v / speed - 1):+.1f} %), "
                           f"the file states {speed:.3f} m/s: simulate the measured condition (--config with that "
                           "[condition] speed_m_per_s); no effect fitted",
                           {"speed_m_per_s": v, "stated_m_per_s": speed, "by": "sleeper-passing line",
                            "per_wheel_m_per_s": lines}, blocks_fitting=True))
        return out
    for k, arc in sorted(rec.arc_m.items()):
        if arc.size < 10 or speed <= 0:
            continue
        s = np.unwrap(np.asarray(arc, float), period=circ)
        t = np.arange(s.size) / rec.fs_hz
        v = float(np.polyfit(t, s, 1)[0])
        if abs(v / speed - 1.0) > SPEED_TOLERANCE:
            out.append(Finding("speed", f"wheel{k}/position",
                               f"wheel {k} runs at {v:.3f} m/s in the data ({100 * (v / speed - 1):+.1f} %), the file "
                               f"states {speed:.3f} m/s: simulate the measured condition (--config with that "
                               "[condition] speed_m_per_s); no effect fitted",
                               {"speed_m_per_s": v, "stated_m_per_s": speed}, blocks_fitting=True))
            break  # one wheel says it: both ride on the same beam
    return out


def sleeper_passing_speeds(rec: Record, cfg: RigConfig, stated_m_per_s: float) -> dict[int, float]:
    """Per wheel, the speed (m/s) its dynamometer Z's sleeper-passing line gives: the
    largest spectral line within 15 % of stated speed / mean span, at least 8 dB out of
    its neighbourhood (0.25 Hz bins, parabolic peak), times the mean span. A witness of
    the speed independent of the position channel (which an import may have made from
    the stated speed); wheels without a clear line are left out."""
    from scipy.signal import welch

    span = cfg.track.layout.circumference_m / cfg.track.layout.n_sleepers
    f0 = stated_m_per_s / span
    out: dict[int, float] = {}
    for k in (1, 2):
        x = rec.channels.get(f"wheel{k}/dynamometer/Z")
        if x is None or x.size < int(2 * rec.fs_hz) or f0 <= 0:
            continue
        f, p = welch(x - x.mean(), rec.fs_hz, nperseg=min(x.size, int(4 * rec.fs_hz)))
        sel = np.flatnonzero((f > 0.85 * f0) & (f < 1.15 * f0))
        if sel.size < 5:
            continue
        db = 10 * np.log10(p + 1e-300)
        i = int(sel[np.argmax(db[sel])])
        if db[i] - float(np.median(db[sel])) < 8.0 or i in (sel[0], sel[-1]):
            continue
        a, b, c = db[i - 1], db[i], db[i + 1]
        fp = f[i] + 0.5 * (a - c) / (a - 2 * b + c) * (f[1] - f[0])
        out[k] = float(fp * span)
    return out


def _runs_of_equal(x: NDArray[np.float64]) -> tuple[int, int]:
    """Longest run of identical consecutive samples and where it starts."""
    same = np.concatenate([[False], x[1:] == x[:-1], [False]])
    edges = np.flatnonzero(np.diff(same.astype(np.int8)))
    if edges.size == 0:
        return 1, 0
    starts, stops = edges[0::2], edges[1::2]
    i = int(np.argmax(stops - starts))
    return int(stops[i] - starts[i] + 1), int(starts[i] - 1)


def health_findings(rec: Record, cfg: RigConfig) -> list[Finding]:
    """Dead channels, dropouts, clipping, mains lines and the dynamometer's static axes."""
    from scipy.signal import welch

    out: list[Finding] = []
    fs = rec.fs_hz
    hold = max(3, int(round(DROPOUT_S * fs)))
    for name, x in rec.channels.items():
        x = np.asarray(x, float)
        sd = float(np.std(x))
        if sd == 0.0 or np.ptp(x) == 0.0:
            out.append(Finding("dead", name, f"{name} is constant ({x[0]:g}): a dead channel or an unplugged sensor",
                               {"value": float(x[0])}))
            continue
        run, at = _runs_of_equal(x)
        if run >= hold:
            out.append(Finding("dropout", name, f"{name} holds {x[at]:g} for {run} samples ({1e3 * run / fs:.1f} ms) "
                               f"from {at / fs:.3f} s: a dropout", {"samples": run, "start_s": at / fs}))
        for lim in (x.max(), x.min()):
            # a continuous signal reaches its extreme once; a clipped one sits on it
            hits = int(np.count_nonzero(x == lim))
            if hits >= max(5, int(1e-4 * x.size)):
                out.append(Finding("clipping", name, f"{name} sits at {lim:g} in {hits} samples: clipped at the "
                                   "ADC's or the sensor's range", {"value": float(lim), "samples": hits}))
                break
        if x.size >= 4 * int(fs):
            f, p = welch(x - x.mean(), fs, nperseg=int(2 * fs))  # 0.5 Hz lines
            db = 10 * np.log10(p + 1e-300)
            for mains in (50.0, 60.0):
                lines = []
                for h in (1, 2, 3):
                    i = int(round(h * mains / (f[1] - f[0])))
                    near = db[max(i - 20, 0):i + 21]
                    if db[i] - float(np.median(near)) > MAINS_PROMINENCE_DB and db[i] >= near.max() - 1e-9:
                        lines.append(h * mains)
                if len(lines) >= 2:
                    out.append(Finding("mains", name, f"{name} carries narrow lines at {', '.join(f'{v:g}' for v in lines)} "
                                       f"Hz: mains hum ({mains:g} Hz) picked up by the channel", {"lines_hz": lines}))
    for k in (1, 2):
        ch = {a: rec.channels.get(f"wheel{k}/dynamometer/{a}") for a in "XYZ"}
        if any(v is None for v in ch.values()):
            continue
        m = {a: float(np.mean(v)) for a, v in ch.items()}
        big = max(m, key=lambda a: abs(m[a]))
        if big != "Z":
            out.append(Finding("axis", f"wheel{k}/dynamometer/{big}",
                               f"wheel {k}'s dynamometer carries the static load ({m[big]:.0f} N) on {big}, not Z: "
                               "swapped axes", {"mean_n": m}))
        elif m["Z"] < 0:
            out.append(Finding("axis", f"wheel{k}/dynamometer/Z",
                               f"wheel {k}'s dynamometer Z reads the load negative ({m['Z']:.0f} N): a reversed axis",
                               {"mean_n": m}))
        torque = cfg.condition.braking_torque_nm
        expect = -np.sign(torque) * abs(torque) / cfg.wheel.wheel_radius_m
        if abs(expect) > 50.0 and np.sign(m["X"]) != np.sign(expect) and abs(m["X"]) > 0.5 * abs(expect):
            out.append(Finding("axis", f"wheel{k}/dynamometer/X",
                               f"wheel {k}'s dynamometer X reads {m['X']:.0f} N where the braking torque gives "
                               f"about {expect:.0f} N: a reversed axis", {"mean_n": m, "expected_x_n": float(expect)}))
    return out


def data_findings(rec: Record, cfg: RigConfig) -> list[Finding]:
    """Every check, the condition first."""
    return condition_findings(rec, cfg) + health_findings(rec, cfg)
