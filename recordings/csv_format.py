"""CSV exports: a header row of channel names (unit in brackets, ``W1_DYN_Z [N]``, or a
second row of units), a time column (``time_s``, ``time``, ``t``; seconds) or a fixed
rate given by the caller, one row per sample. Floats are written with 17 significant
digits, so a round trip is bit-exact."""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from recordings.measured import ImportError_, Signals

TIME_NAMES = ("time_s", "time", "t", "t_s", "Time", "TIME")
_UNIT = re.compile(r"^(.*?)\s*\[(.*)\]\s*$")


def _split(line: str, delim: str) -> list[str]:
    return [c.strip().strip('"') for c in line.rstrip("\r\n").split(delim)]


def read_csv(path: str | Path, rate_hz: float | None = None) -> Signals:
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ImportError_(f"{p}: cannot read ({exc})") from None
    lines = text.splitlines()
    if len(lines) < 2:
        raise ImportError_(f"{p}: line 1: expected a header row and data rows")
    delim = ";" if lines[0].count(";") > lines[0].count(",") else ","
    header = _split(lines[0], delim)
    names, units = [], []
    for h in header:
        m = _UNIT.match(h)
        names.append(m.group(1) if m else h)
        units.append(m.group(2) if m else None)
    first_data = 1
    second = _split(lines[1], delim)
    try:
        [float(x) for x in second]
    except ValueError:
        units = [u if u is not None else (s or None) for u, s in zip(units, second + [""] * len(units))]
        first_data = 2
    if len(set(names)) != len(names):
        raise ImportError_(f"{p}: line 1: duplicate column names")
    body = "\n".join(lines[first_data:])
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=delim, ndmin=2)
    except ValueError:
        # find the first bad row for the message
        for i, ln in enumerate(lines[first_data:], start=first_data + 1):
            if not ln.strip():
                continue
            f = _split(ln, delim)
            if len(f) != len(names):
                raise ImportError_(f"{p}: line {i}: {len(f)} fields, the header has {len(names)} "
                                   f"(missing or extra column)") from None
            for c, x in zip(names, f):
                try:
                    float(x)
                except ValueError:
                    raise ImportError_(f"{p}: line {i}, column {c!r}: not a number: {x!r}") from None
        raise ImportError_(f"{p}: unreadable data rows") from None
    if data.shape[1] != len(names):
        raise ImportError_(f"{p}: line {first_data + 1}: {data.shape[1]} fields, the header has {len(names)}")
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ImportError_(f"{p}: line {first_data + 1 + r}, column {names[c]!r}: NaN or infinite value")
    tcol = next((i for i, n in enumerate(names) if n in TIME_NAMES), None)
    t0 = 0.0
    if tcol is not None:
        t = data[:, tcol]
        dt = np.diff(t)
        if np.any(dt <= 0):
            r = int(np.flatnonzero(dt <= 0)[0])
            raise ImportError_(f"{p}: line {first_data + 2 + r}: time does not increase ({t[r]:.9g} -> {t[r + 1]:.9g} s)")
        step = (t[-1] - t[0]) / (len(t) - 1)
        dev = np.abs(dt - step)
        if np.any(dev > 1e-6 * step + 1e-9):
            r = int(np.argmax(dev))
            raise ImportError_(f"{p}: line {first_data + 2 + r}: sampling is not uniform "
                               f"({dt[r]:.9g} s step, {step:.9g} s on average)")
        rate = 1.0 / step
        if rate_hz is not None and abs(rate - rate_hz) > 1e-6 * rate_hz:
            raise ImportError_(f"{p}: the time column says {rate:.6g} Hz, --rate says {rate_hz:g} Hz")
        # snap to the nominal rate when the column is a rounded 1/rate grid
        rate = float(rate_hz or (round(rate) if abs(rate - round(rate)) < 1e-6 * rate else rate))
        t0 = float(t[0])
    elif rate_hz is None:
        raise ImportError_(f"{p}: line 1: no time column ({', '.join(TIME_NAMES[:3])}) and no --rate given")
    else:
        rate = float(rate_hz)
    sig = Signals(rate, t0_s=t0)
    for i, (n, u) in enumerate(zip(names, units)):
        if i == tcol:
            continue
        sig.channels[n] = np.ascontiguousarray(data[:, i])
        sig.units[n] = u
    return sig


def write_csv(sig: Signals, path: str | Path) -> None:
    p = Path(path)
    names = list(sig.channels)
    t = sig.t0_s + np.arange(sig.n) / sig.rate_hz
    cols = np.column_stack([t] + [sig.channels[n] for n in names])
    header = ",".join(["time_s"] + [f"{n} [{sig.units.get(n) or '1'}]" for n in names])
    tmp = p.with_name(p.name + ".part")
    np.savetxt(tmp, cols, delimiter=",", header=header, comments="", fmt="%.17g")
    tmp.replace(p)
