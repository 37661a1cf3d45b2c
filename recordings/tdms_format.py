"""LabVIEW TDMS exports (npTDMS): one group per instrument or a single group, one
channel per signal, waveform properties ``wf_increment`` (s) and ``wf_start_offset``
(s) for the timing and ``unit_string`` for the unit, as LabVIEW's DAQmx logging
writes them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from recordings.measured import ImportError_, Signals


def read_tdms(path: str | Path, rate_hz: float | None = None) -> Signals:
    from nptdms import TdmsFile

    import logging

    for name in [n for n in logging.root.manager.loggerDict if n.startswith("nptdms")] + ["nptdms"]:
        logging.getLogger(name).setLevel(logging.ERROR)  # we report damage ourselves, in one line
    p = Path(path)
    try:
        f = TdmsFile.read(p)
        chans = [(g.name, c) for g in f.groups() for c in g.channels()]
        data = {c.name: np.asarray(c[:], dtype=float) for _g, c in chans}
    except OSError as exc:
        raise ImportError_(f"{p}: cannot read ({exc})") from None
    except Exception as exc:  # npTDMS raises ValueError/struct.error/EOFError on damaged files
        raise ImportError_(f"{p}: not a readable TDMS file, truncated or damaged ({type(exc).__name__}: {exc})") from None
    if not chans:
        raise ImportError_(f"{p}: no channels")
    rates, offsets = set(), set()
    sig = Signals(0.0)
    for g, c in chans:
        inc = c.properties.get("wf_increment")
        if inc:
            rates.add(1.0 / float(inc))
        offsets.add(float(c.properties.get("wf_start_offset", 0.0)))
        if c.name in sig.channels:
            raise ImportError_(f"{p}: group {g!r}: channel name {c.name!r} appears twice")
        sig.channels[c.name] = data[c.name]
        sig.units[c.name] = c.properties.get("unit_string")
    if len({len(x) for x in sig.channels.values()}) != 1:
        raise ImportError_(f"{p}: channels of different lengths (a truncated segment?)")
    if rates:
        if max(rates) - min(rates) > 1e-9 * max(rates):
            raise ImportError_(f"{p}: channels at different rates {sorted(rates)}")
        rate = rates.pop()
        rate = float(round(rate)) if abs(rate - round(rate)) < 1e-6 * rate else rate
    elif rate_hz is None:
        raise ImportError_(f"{p}: no wf_increment property and no --rate given")
    else:
        rate = float(rate_hz)
    sig.rate_hz = float(rate_hz or rate)
    sig.t0_s = min(offsets) if offsets else 0.0
    return sig


def write_tdms(sig: Signals, path: str | Path, group: str = "vtrack") -> None:
    from nptdms import ChannelObject, TdmsWriter

    p = Path(path)
    tmp = p.with_name(p.name + ".part")
    with TdmsWriter(str(tmp)) as w:
        objs = [ChannelObject(group, n, np.asarray(x, float),
                              properties={"wf_increment": 1.0 / sig.rate_hz, "wf_start_offset": sig.t0_s,
                                          "unit_string": sig.units.get(n) or "1"})
                for n, x in sig.channels.items()]
        w.write_segment(objs)
    tmp.replace(p)
