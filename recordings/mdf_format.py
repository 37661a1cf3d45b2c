"""ASAM MDF4 exports (asammdf): one channel per signal with its master time channel
and unit; the rate comes from the time stamps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from recordings.measured import ImportError_, Signals


def read_mdf(path: str | Path, rate_hz: float | None = None) -> Signals:
    from asammdf import MDF

    import gc
    import sys

    p = Path(path)
    try:
        mdf = MDF(str(p))
    except OSError as exc:
        raise ImportError_(f"{p}: cannot read ({exc})") from None
    except Exception as exc:  # asammdf raises many kinds on a damaged file
        # the half-built reader complains from its destructor: keep that off stderr
        hook, sys.unraisablehook = sys.unraisablehook, lambda _u: None
        try:
            exc.__traceback__ = None
            gc.collect()
        finally:
            sys.unraisablehook = hook
        raise ImportError_(f"{p}: not a readable MDF file, truncated or damaged ({type(exc).__name__}: {exc})") from None
    try:
        names = [n for n in mdf.channels_db if n not in ("time", "t")]
        sig = Signals(0.0)
        ts = None
        for n in names:
            s = mdf.get(n)
            if ts is None:
                ts = np.asarray(s.timestamps, float)
            elif len(s.timestamps) != len(ts) or not np.array_equal(s.timestamps, ts):
                raise ImportError_(f"{p}: channel {n!r} has its own time base (one rate per import)")
            sig.channels[n] = np.asarray(s.samples, dtype=float)
            sig.units[n] = s.unit or None
    except ImportError_:
        raise
    except Exception as exc:
        raise ImportError_(f"{p}: damaged channel data ({type(exc).__name__}: {exc})") from None
    finally:
        mdf.close()
    if ts is None or len(ts) < 2:
        raise ImportError_(f"{p}: no channels with samples")
    dt = np.diff(ts)
    if np.any(dt <= 0):
        raise ImportError_(f"{p}: sample {int(np.flatnonzero(dt <= 0)[0]) + 1}: time does not increase")
    step = (ts[-1] - ts[0]) / (len(ts) - 1)
    rate = 1.0 / step
    sig.rate_hz = float(rate_hz or (round(rate) if abs(rate - round(rate)) < 1e-6 * rate else rate))
    sig.t0_s = float(ts[0])
    return sig


def write_mdf(sig: Signals, path: str | Path) -> None:
    from asammdf import MDF, Signal

    p = Path(path)
    t = sig.t0_s + np.arange(sig.n) / sig.rate_hz
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.asarray(x, float), t, name=n, unit=sig.units.get(n) or "") for n, x in sig.channels.items()],
               comment="vtrack export")
    tmp = p.with_name(p.name + ".part.mf4")
    mdf.save(str(tmp), overwrite=True)
    mdf.close()
    tmp.replace(p)
