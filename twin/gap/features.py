"""What the gap is measured on: band levels per channel, forces along the ring, and the
high-frequency contact force sleeper by sleeper - per short segment of a run, so any
subset of segments (the fit half, the held-out half) gives its own estimate.

- ``bands``: 1/3-octave band levels (dB re 1 unit^2) of every channel, 25 Hz-10 kHz
  (Welch, Hann, 2048 samples; below 90 Hz, where sleeper passing and its harmonics lie,
  half-segment windows), per segment.
- ``ring``: mean dynamometer force (N) in 16 equal sectors of the ring, by the wheel's
  arc: where a quasi-static cause (an out-of-round ring) shows.
  The rail sensor's band levels come from its pass-by windows only (one span centred on
  its sleeper, as the rig analyses it, for the bands that window resolves; six spans
  centred on the same pass-by below; a pass-by belongs to the segment holding its
  centre): between pass-bys the rail at the sensor hardly moves, and whole-segment
  levels would only measure how close the wheels happened to be.
- ``sleeper``: level (dB re 1 N^2) of the dynamometer force while a wheel is within
  half a span of each sleeper, both wheels pooled, in four bands: vertical 60-600 Hz,
  1.6-3.2 and 3.2-6 kHz, and lateral 5-60 Hz (sleeper passing): where a local cause
  shows (a dip or a hanging sleeper low, a missing clip high; a hanging sleeper or a
  missing clip in the lateral force's sleeper-passing line, which the roughness hardly
  moves).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal
from scipy.stats import chi2

from twin.gap.record import Record

SEGMENT_S = 0.25
EDGE_S = 0.05  # the band-pass's edges (and the run's first instants) stay out of the ring and sleeper sums
N_SECTORS = 16
# a sector mean over fewer samples than this share of a typical sector's (in the same
# set of segments) is a few milliseconds of the dynamics, not a mean force: left out
RING_MIN_SHARE = 0.25
# the force sleeper by sleeper: vertical below 1 kHz (a dip, a hanging sleeper: the
# wheel's P2 response) and above 1.6 kHz (a missing clip); lateral at sleeper passing,
# 5-60 Hz, where a hanging sleeper or a missing clip changes the rail's lateral support
# under the creep force, a line the roughness hardly moves (10 s: a pad lost at sleeper
# 43 -7 to -13 dB there, a clip missing at 30 +1 to +2.5 dB, against 0.3 dB between two
# rail roughness realisations; their vertical force moves by 0.3-3 dB against 0.5-2 dB;
# BENCHMARKS "Where a local defect shows")
SLEEPER_BANDS_HZ = ((60.0, 600.0), (1600.0, 3200.0), (3200.0, 6000.0), (5.0, 60.0))
SLEEPER_AXES = ("Z", "Z", "Z", "Y")  # the dynamometer axis of each sleeper band
BAND_CENTRES_HZ = np.array([10 ** (k / 10) for k in range(14, 41)])  # 25 Hz .. 10 kHz
BAND_EDGES_HZ = np.column_stack([BAND_CENTRES_HZ * 2 ** (-1 / 6), BAND_CENTRES_HZ * 2 ** (1 / 6)])
NPERSEG = 2048
FEW_SEGMENTS = 6  # a feature seen in this many segments of a half or fewer has its spread pooled
# the bands below this (sleeper passing and its harmonics: tens of Hz) from half-segment
# Welch windows (8 Hz bins at 25.6 kHz): 2048 samples would leave a 1/3-octave band there
# with no bin; a rail pass-by window (one span, ~30 ms) cannot resolve them at all
LOW_BANDS_BELOW_HZ = 90.0
LOW = BAND_CENTRES_HZ < LOW_BANDS_BELOW_HZ
# a pass-by band level is an estimate only where its window spans the band with a few
# resolution cells: below that (a one-span window, 35 ms, below ~560 Hz) the "level" is
# the leakage of the window's pass-by pulse into the band, which a change of the rail's
# restraint anywhere on the ring moves (10 s, a clip missing at the sensor's sleeper:
# rail X at 400-500 Hz sited it at sleeper 54); those bands take a longer window centred
# on the same pass-by, which at 100 Hz holds three cells again
PASSBY_MIN_CELLS = 3.0
PASSBY_LONG_SPANS = 6


@dataclass
class SegmentFeatures:
    """Per segment: band levels (seg, ch, band), ring sums and counts (seg, ch, sector),
    sleeper power sums and counts (seg, wheel, band x sleeper)."""

    channels: list[str]
    ring_channels: list[str]
    bands: NDArray[np.float64]
    ring_sum: NDArray[np.float64]
    ring_n: NDArray[np.float64]
    sleeper_sum: NDArray[np.float64]
    sleeper_n: NDArray[np.float64]

    @property
    def n_segments(self) -> int:
        return self.bands.shape[0]

    def combine(self, idx: NDArray[np.int64] | slice | None = None,
                sleeper_wheel: int | None = None) -> dict[str, NDArray[np.float64]]:
        """Feature values over a set of segments: mean band level, sector mean force,
        sleeper level (NaN where the set never passed the sleeper). ``sleeper_wheel``:
        the sleeper levels of that wheel only, over the whole record - a local cause
        must be seen by the held-out half, and a short record passes each sleeper about
        once per wheel, so the halves split the sleeper passes by wheel, not by time."""
        idx = slice(None) if idx is None else idx
        if sleeper_wheel is None:
            sls, sln = self.sleeper_sum[idx].sum(axis=(0, 1)), self.sleeper_n[idx].sum(axis=(0, 1))
        else:
            sls, sln = self.sleeper_sum[:, sleeper_wheel - 1].sum(axis=0), self.sleeper_n[:, sleeper_wheel - 1].sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            bb = self.bands[idx]
            n_ok = np.sum(np.isfinite(bb), axis=0)
            b = np.where(n_ok > 0, np.nansum(bb, axis=0) / np.maximum(n_ok, 1), np.nan)
            rn = self.ring_n[idx].sum(axis=0)
            typical = np.array([np.median(r[r > 0]) if np.any(r > 0) else 0.0 for r in rn])[:, None]
            ring = np.where(rn >= RING_MIN_SHARE * typical, self.ring_sum[idx].sum(axis=0) / rn, np.nan)
            sl = 10 * np.log10(sls / sln)
        return {"bands": b, "ring": ring, "sleeper": np.where(np.isfinite(sl), sl, np.nan)}

    def segment_spread(self, idx: NDArray[np.int64]) -> dict[str, NDArray[np.float64]]:
        """Standard error of the combined feature over the segments (segment-to-segment scatter)."""
        with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows (no pass-by) are expected
            bb = self.bands[idx]
            nb = np.sum(np.isfinite(bb), axis=0)
            sd = np.sqrt(np.nansum((bb - np.nanmean(bb, axis=0)) ** 2, axis=0) / np.maximum(nb - 1, 1))
            # a channel seen in one segment only (a rail pass-by) takes its channel's median spread
            row_med = np.nanmedian(np.where(nb > 1, sd, np.nan), axis=1, keepdims=True)
            sd = np.where(nb > 1, sd, row_med)
            # a channel seen in a few segments only (the rail's pass-bys: about three a half in
            # 10 s) has a spread of few degrees of freedom: never below its row's median,
            # scaled as the median of a chi-square sample variance says (sigma^2 chi2.median(dof) / dof)
            few = (np.nanmax(nb, axis=1, keepdims=True) <= FEW_SEGMENTS) & (nb > 1)
            dof = np.maximum(nb - 1, 1)
            sd = np.where(few, np.fmax(sd, row_med * np.sqrt(dof / chi2.median(dof))), sd)
            b = sd / np.sqrt(np.maximum(nb, 1))
            per = self.ring_sum[idx] / self.ring_n[idx]
            cnt = np.sum(np.isfinite(per), axis=0)
            sd = np.nanstd(per, axis=0, ddof=1) if len(idx) > 1 else np.full(per.shape[1:], np.nan)
            # a sector seen in one segment only has no spread of its own: the channel's median
            sd = np.where(cnt > 1, sd, np.nanmedian(np.where(cnt > 1, sd, np.nan), axis=1, keepdims=True))
            ring = sd / np.sqrt(np.maximum(cnt, 1))
        return {"bands": b, "ring": ring}


def channel_order(rec: Record) -> list[str]:
    return sorted(rec.channels)


def band_levels(x: NDArray[np.float64], fs: float) -> NDArray[np.float64]:
    """(..., n) -> (..., n_bands) 1/3-octave band levels, dB re 1 unit^2 (the low bands
    from windows of half the record, the rest from 2048-sample windows)."""
    f, p = signal.welch(x, fs, nperseg=min(NPERSEG, x.shape[-1]), axis=-1)
    out = _third_octaves(f, p)
    fl, pl = signal.welch(x, fs, nperseg=max(x.shape[-1] // 2, 1), axis=-1)
    out[..., LOW] = _third_octaves(fl, pl)[..., LOW]
    return out


def _third_octaves(f: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """A one-sided PSD (..., n_freq) summed into the 1/3-octave bands, dB (NaN for a
    band with no bin)."""
    df = f[1] - f[0]
    out = np.empty(p.shape[:-1] + (len(BAND_CENTRES_HZ),))
    for i, (lo, hi) in enumerate(BAND_EDGES_HZ):
        sel = (f >= lo) & (f < hi)
        out[..., i] = 10 * np.log10(np.sum(p[..., sel], axis=-1) * df + 1e-30) if sel.any() else np.nan
    return out


def segment_features(rec: Record, circumference_m: float, n_sleepers: int, sensor_arc_m: float | None = None,
                     span_m: float = 0.125) -> SegmentFeatures:
    chans = channel_order(rec)
    ring_ch = [c for c in chans if "/dynamometer/" in c]
    fs = rec.fs_hz
    L = int(round(SEGMENT_S * fs))
    nseg = rec.n // L
    if nseg < 4:
        raise ValueError(f"recording of {rec.duration_s:.2f} s is too short for the diagnosis (needs at least "
                         f"{4 * SEGMENT_S:g} s)")
    X = np.stack([rec.channels[c][: nseg * L] for c in chans]).reshape(len(chans), nseg, L).transpose(1, 0, 2)
    bands = band_levels(X, fs)
    rail = [i for i, c in enumerate(chans) if c.startswith("track/")]
    if rail:
        _passby_bands(rec, chans, rail, bands, L, circumference_m, sensor_arc_m, span_m)
    ring_sum = np.zeros((nseg, len(ring_ch), N_SECTORS))
    ring_n = np.zeros((nseg, len(ring_ch), N_SECTORS))
    nb = len(SLEEPER_BANDS_HZ)
    sos = [signal.butter(4, b, btype="bandpass", fs=fs, output="sos") for b in SLEEPER_BANDS_HZ]
    sl_sum = np.zeros((nseg, 2, nb * n_sleepers))
    sl_n = np.zeros((nseg, 2, nb * n_sleepers))
    seg_of = np.repeat(np.arange(nseg), L)
    w_edge = np.ones(nseg * L)
    e = int(round(EDGE_S * fs))
    w_edge[:e] = 0.0
    w_edge[-e:] = 0.0
    for k in (1, 2):
        arc = np.mod(rec.arc_m[k][: nseg * L], circumference_m)
        sec = np.minimum((arc / circumference_m * N_SECTORS).astype(np.int64), N_SECTORS - 1)
        flat = seg_of * N_SECTORS + sec
        cnt = np.bincount(flat, w_edge, nseg * N_SECTORS).reshape(nseg, N_SECTORS)
        for i, c in enumerate(ring_ch):  # a wheel's sectors count for its own channels only
            if c.startswith(f"wheel{k}/"):
                ring_sum[:, i] = np.bincount(flat, w_edge * rec.channels[c][: nseg * L],
                                             nseg * N_SECTORS).reshape(nseg, N_SECTORS)
                ring_n[:, i] = cnt
        s = np.clip(rec.sleeper[k][: nseg * L], 1, n_sleepers) - 1
        for j, (so, ax) in enumerate(zip(sos, SLEEPER_AXES)):
            z = rec.channels[f"wheel{k}/dynamometer/{ax}"]
            hp = signal.sosfiltfilt(so, z - z.mean())[: nseg * L]
            flat = seg_of * (nb * n_sleepers) + j * n_sleepers + s
            sl_sum[:, k - 1] += np.bincount(flat, w_edge * hp**2, nseg * nb * n_sleepers).reshape(nseg, -1)
            sl_n[:, k - 1] += np.bincount(flat, w_edge, nseg * nb * n_sleepers).reshape(nseg, -1)
    return SegmentFeatures(chans, ring_ch, bands, ring_sum, ring_n, sl_sum, sl_n)


def _passby_bands(rec: Record, chans: list[str], rail: list[int], bands: NDArray[np.float64], L: int,
                  circumference_m: float, sensor_arc_m: float | None, span_m: float) -> None:
    """Replace the rail channels' segment band levels by their pass-by band levels (mean
    over the pass-bys centred in each segment; NaN where a segment has none).

    A band takes its level from the shortest window centred on the pass-by that spans it
    with ``PASSBY_MIN_CELLS`` resolution cells: the one-span window from about 560 Hz up
    (at the rig's 12 km/h), ``PASSBY_LONG_SPANS`` spans below; a band neither resolves is
    NaN."""
    from sensors.instruments import passby_windows

    if sensor_arc_m is None:
        sensor_arc_m = 0.0
    nseg = bands.shape[0]
    nb = bands.shape[2]
    acc = np.zeros((nseg, len(rail), nb))
    cnt = np.zeros((nseg, nb))
    def add(seg: int, lo: int, hi: int, use: NDArray[np.bool_]) -> None:
        x = np.stack([rec.channels[chans[i]][lo:hi] for i in rail])
        acc[seg][:, use] += _window_band_levels(x, rec.fs_hz)[:, use]
        cnt[seg, use] += 1

    for k in (1, 2):
        for a, b in passby_windows(rec.arc_m[k], sensor_arc_m, span_m, circumference_m):
            c = (a + b) // 2
            seg = c // L
            if b - a < 64 or seg >= nseg or a == 0 or b >= rec.n:
                continue  # a pass-by cut by the record's ends is not a whole window
            short = passby_resolved(b - a, rec.fs_hz)
            add(seg, a, b, short)
            h = (PASSBY_LONG_SPANS * (b - a)) // 2
            if c - h > 0 and c + h < rec.n:
                add(seg, c - h, c + h, passby_resolved(2 * h, rec.fs_hz) & ~short)
    # NaN where no window resolved a band (the sleeper-passing bands always: no window does)
    with np.errstate(invalid="ignore", divide="ignore"):
        bands[:, rail, :] = acc / np.where(cnt > 0, cnt, np.nan)[:, None, :]


def passby_resolved(n_samples: int, fs_hz: float) -> NDArray[np.bool_]:
    """The 1/3-octave bands a Hann window of ``n_samples`` resolves: each spans at least
    ``PASSBY_MIN_CELLS`` of its resolution cells (equivalent noise bandwidth 1.5 / T)."""
    width = BAND_EDGES_HZ[:, 1] - BAND_EDGES_HZ[:, 0]
    return (width * n_samples / fs_hz / 1.5 >= PASSBY_MIN_CELLS) & ~LOW


def _window_band_levels(x: NDArray[np.float64], fs: float) -> NDArray[np.float64]:
    """Band levels of one short window (Hann periodogram, zero-padded to 2048 points),
    so the 1/3-octave bands get their share of bins even from a 35 ms window."""
    f, p = signal.periodogram(x - x.mean(axis=-1, keepdims=True), fs, window="hann", nfft=max(NPERSEG, x.shape[-1]),
                              axis=-1)
    return _third_octaves(f, p)


def characteristic_bands(cfg_wheel, speed_m_per_s: float, span_m: float,  # noqa: ANN001
                         p2_hz: float | None) -> list[tuple[str, float, float]]:
    """(name, f_lo, f_hi) of the bands the model's own physics defines: the P2 resonance
    (left out where ``p2_hz`` is None), sleeper passing and its first harmonics, the axle
    bending mode and the wheel modes."""
    f_sp = speed_m_per_s / span_m
    out = [] if p2_hz is None else [("P2", 0.85 * p2_hz, 1.15 * p2_hz)]
    out += [(f"sleeper passing x{k}", k * f_sp - 2.0, k * f_sp + 2.0) for k in (1, 2, 3)]
    out.append(("axle bending", 0.95 * cfg_wheel.axle_bending_hz, 1.05 * cfg_wheel.axle_bending_hz))
    for m in cfg_wheel.flexible_modes:
        out.append((f"wheel mode {m.frequency_hz:.0f} Hz", 0.97 * m.frequency_hz, 1.03 * m.frequency_hz))
    return out


def band_levels_in(rec: Record, bands: list[tuple[str, float, float]], n_parts: int = 4) -> dict[str, NDArray[np.float64]]:
    """Per channel: (n_parts, n_bands) levels (dB) of the named bands over consecutive
    parts of the record (fine Welch, 8192 samples, so sleeper passing resolves)."""
    out = {}
    for c in channel_order(rec):
        x = rec.channels[c]
        parts = np.array_split(x, n_parts)
        rows = []
        for part in parts:
            f, p = signal.welch(part - part.mean(), rec.fs_hz, nperseg=min(8192, part.size))
            df = f[1] - f[0]
            rows.append([10 * np.log10(np.sum(p[(f >= lo) & (f <= hi)]) * df + 1e-30) for _n, lo, hi in bands])
        out[c] = np.array(rows)
    return out
