"""The rail sensor's pass-by band levels: each 1/3-octave band from a window centred on
the pass-by that resolves it (synthetic records, so the true level is known)."""

from __future__ import annotations

import numpy as np
import pytest

from twin.gap.features import BAND_CENTRES_HZ, segment_features, passby_resolved
from twin.gap.record import Record

FS = 25600.0
SPAN = 0.12566  # m, the ring's sleeper spacing
CIRC = 100 * SPAN
SENSOR_ARC = 74 * SPAN
SPEED = 12 / 3.6  # m/s, the rig's nominal 12 km/h


def _band(f_hz: float) -> int:
    return int(np.argmin(np.abs(BAND_CENTRES_HZ - f_hz)))


def test_a_one_span_window_resolves_the_bands_from_about_600_hz_only():
    n = int(round(SPAN / SPEED * FS))  # one span at 12 km/h: 965 samples, 38 ms
    short = passby_resolved(n, FS)
    first = BAND_CENTRES_HZ[np.argmax(short)]
    # a band needs three Hann resolution cells (1.5 / T = 40 Hz each): 0.23 f >= 120 Hz
    assert 500 < first < 700, first
    assert short[BAND_CENTRES_HZ >= first].all()
    six = passby_resolved(6 * n, FS)
    assert six[(BAND_CENTRES_HZ > 90) & (BAND_CENTRES_HZ < 10_000)].all()
    assert not six[BAND_CENTRES_HZ < 90].any()  # the sleeper-passing bands stay out of a pass-by


def _record(rail: np.ndarray) -> Record:
    n = rail.size
    t = np.arange(n) / FS
    ch = {f"track/s075/rail/{a}": rail.copy() for a in "XYZ"}
    for k in (1, 2):
        for a in "XYZ":
            ch[f"wheel{k}/dynamometer/{a}"] = np.full(n, 4500.0 if a == "Z" else 0.0)
    arc = {1: SPEED * t + 0.3, 2: SPEED * t + 0.3 + 0.5 * CIRC}
    sl = {k: (np.floor(np.mod(arc[k], CIRC) / SPAN).astype(np.int64) + 1) for k in (1, 2)}
    return Record(FS, ch, arc, sl)


@pytest.mark.parametrize("f_hz", [126.0, 251.0, 501.0, 2000.0])
def test_a_pass_by_band_level_is_the_signals_own_in_every_resolved_band(f_hz):
    # a steady sine of amplitude A on the rail: every pass-by window sees A^2 / 2 in its
    # band, whichever window (one span above ~600 Hz, six spans below) the band comes from
    a = 3.0
    n = int(8 * FS)
    rail = a * np.sin(2 * np.pi * f_hz * np.arange(n) / FS)
    f = segment_features(_record(rail), CIRC, 100, SENSOR_ARC, SPAN)
    i = f.channels.index("track/s075/rail/Z")
    lv = f.bands[:, i, _band(f_hz)]
    seen = np.isfinite(lv)
    assert seen.sum() >= 3  # both wheels pass the sensor in 8 s
    assert np.allclose(lv[seen], 10 * np.log10(a * a / 2), atol=0.5), lv[seen]
    # the segments without a pass-by have no rail level at all
    assert not np.isfinite(f.bands[~seen, i, :]).any()
