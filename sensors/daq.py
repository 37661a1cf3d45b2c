"""The DAQ chain common to every channel: anti-alias filter, sampling, ADC, noise.

Order of the chain, as in a rig DAQ: the sensor's output voltage (physical value times
sensitivity plus offset) goes through the analogue anti-alias filter (an elliptic
low-pass, modelled at the simulation rate), is sampled at the DAQ rate (an integer
fraction of the simulation rate), picks up the channel's noise floor (white over the
DAQ band, as noise floors are specified) and is converted by an ADC
of ``bits`` over +-``range_v``: rounded to the nearest code and clipped at the end codes,
with every clipped sample flagged (never wrapped). Readings are the codes scaled back to
engineering units with the channel's calibration.

Every stage is streaming: filter states, the decimation phase and the noise generator
carry over between blocks, so a signal fed in one block or in many gives the same
samples, bit for bit.

A recording starts as a rig's DAQ starts, with its filters settled: at the first sample
every filter state is the steady state of a signal that has stayed at that sample's
value (``scipy.signal.sosfilt_zi`` times the first value, per channel), so the first
reading is the signal's level, not the transient of a filter switched on at zero. A DAQ
sampling at the simulation rate keeps its anti-alias filter (it filters without
decimating: the simulated band reaches its Nyquist frequency, so the 10 kHz band edge
still matters); no stage is ever dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from numba import njit

from sensors.noise import channel_states, draw_into
from solver_bridge.schema import ParameterError, param

ANALYSIS_BAND_HZ = 10_000.0


@dataclass(frozen=True)
class DAQSettings:
    """Sampling and anti-alias settings shared by all channels of a DAQ."""

    sample_rate_hz: float = param(25600.0, unit="Hz", lo=0.0, lo_open=True, hi=1e6, doc="25.6 or 51.2 kHz on the rig")
    adc_bits: int = param(24, lo=8, hi=32)
    anti_alias_passband_hz: float = param(10000.0, unit="Hz", lo=0.0, lo_open=True, hi=1e6, doc="flat (0.05 dB) to here")
    anti_alias_stopband_db: float = param(90.0, unit="dB", lo=20.0, hi=160.0)
    noise_seed: int = 0

    def _check(self, prefix: str) -> None:
        nyq = 0.5 * self.sample_rate_hz
        if self.anti_alias_passband_hz < ANALYSIS_BAND_HZ:
            raise ParameterError(prefix + "anti_alias_passband_hz", f"must reach the 10 kHz analysis band, got {self.anti_alias_passband_hz:g} Hz")
        if self.anti_alias_passband_hz >= 0.95 * nyq:
            raise ParameterError(
                prefix + "sample_rate_hz",
                f"{self.sample_rate_hz:g} Hz cannot carry {self.anti_alias_passband_hz:g} Hz (needs a Nyquist frequency above "
                f"{self.anti_alias_passband_hz / 0.95:.0f} Hz for the anti-alias transition)",
            )


@dataclass(frozen=True)
class ChannelCalibration:
    """One channel: sensitivity (V per engineering unit), offset (V), ADC input range
    (+- V) and the sensor's noise floor (V rms over the DAQ band)."""

    sensitivity_v_per_unit: float = param(1e-3, unit="V/unit", lo=0.0, lo_open=True, hi=1e3)
    offset_v: float = param(0.0, unit="V", lo=-100.0, hi=100.0)
    range_v: float = param(10.0, unit="V", lo=0.0, lo_open=True, hi=100.0)
    noise_v_rms: float = param(0.0, unit="V", lo=0.0, hi=10.0)


@dataclass
class ChannelBlock:
    """Output of one channel for one block: readings (engineering units), ADC codes and
    the clipping flags, sample by sample."""

    value: NDArray[np.float64]
    code: NDArray[np.int32]  # a 32-bit ADC at most (adc_bits <= 32)
    clipped: NDArray[np.bool_]


def anti_alias_sos(input_rate_hz: float, daq: DAQSettings) -> NDArray[np.float64]:
    """Elliptic low-pass at the simulation rate: flat to the passband edge (unit gain at
    0 Hz), ``anti_alias_stopband_db`` down at the DAQ Nyquist frequency (so nothing
    folds into the band) or, at a DAQ sampling at the simulation rate, just below it."""
    nyq_daq = 0.5 * daq.sample_rate_hz
    wp = daq.anti_alias_passband_hz
    ws = min(nyq_daq, 0.499 * input_rate_hz)
    if ws <= wp * 1.01:
        ws = wp * 1.01
    from scipy import signal  # here, not at import: scipy.signal costs seconds, and the CLI imports this module

    order, wn = signal.ellipord(wp, ws, 0.05, daq.anti_alias_stopband_db, fs=input_rate_hz)
    sos = signal.ellip(order, 0.05, daq.anti_alias_stopband_db, wn, btype="low", output="sos", fs=input_rate_hz)
    # unit gain at 0 Hz (an even-order elliptic sits at the bottom of its ripple there,
    # 0.6 % low on a static load): the DAQ is calibrated statically
    sos[0, :3] /= float(np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)))
    return sos


class DAQBank:
    """Streaming channels sharing one DAQ clock and anti-alias design (see module
    docstring); ``process`` takes (n, n_channels) physical values."""

    def __init__(self, input_rate_hz: float, daq: DAQSettings, cals: list[ChannelCalibration], seed: int) -> None:
        ratio = input_rate_hz / daq.sample_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ParameterError("daq.sample_rate_hz", f"must divide the simulation rate {input_rate_hz:g} Hz, got {daq.sample_rate_hz:g}")
        self.decimation = int(round(ratio))
        self.daq = daq
        self.cals = list(cals)
        nc = len(cals)
        self.sens = np.array([c.sensitivity_v_per_unit for c in cals])
        self.offset = np.array([c.offset_v for c in cals])
        self.noise = np.array([c.noise_v_rms for c in cals])
        self.lsb_v = 2.0 * np.array([c.range_v for c in cals]) / 2**daq.adc_bits
        # the anti-alias stage at every rate, the simulation's own included (then it
        # filters without decimating)
        self.sos = anti_alias_sos(input_rate_hz, daq)
        self.zi = np.zeros((self.sos.shape[0], 2, nc))
        # steady state of the cascade per unit input (DF2T, as sosfilt): the states are
        # set from the first sample of the first block (see the module docstring)
        from scipy.signal import sosfilt_zi

        self.zi_unit = sosfilt_zi(self.sos)
        self.started = False
        self.phase = 0  # samples to skip before the next kept one
        self.noise_state = channel_states(seed, nc)
        self.code_max = 2 ** (daq.adc_bits - 1) - 1
        self.code_min = -(2 ** (daq.adc_bits - 1))

    def process(self, physical: NDArray[np.float64]) -> ChannelBlock:
        """Physical values (n, n_channels) -> readings at the DAQ rate."""
        x = np.ascontiguousarray(physical, dtype=np.float64)
        if x.ndim == 1:
            x = x[:, None]
        if x.shape[1] != self.sens.size:
            raise ValueError(f"expected {self.sens.size} channels, got {x.shape[1]}")
        nc = x.shape[1]
        return self.process_columns((x,), np.zeros(nc, np.int64), np.arange(nc, dtype=np.int64))

    def process_columns(self, sources: tuple[NDArray[np.float64], ...], source_of: NDArray[np.int64],
                        column_of: NDArray[np.int64], second_of: NDArray[np.int64] | None = None,
                        weight: NDArray[np.float64] | None = None) -> ChannelBlock:
        """Channel c reads column ``column_of[c]`` of ``sources[source_of[c]]`` (arrays
        of one shape): the solver's (n, 3) arrays go in as they are. Where
        ``second_of[c] >= 0`` the channel's physical signal is that column plus
        ``weight[c]`` times the same column of ``sources[second_of[c]]`` (a rigid
        wheel's dynamometer: the contact force minus the mass below it times the wheel
        centre's acceleration), formed inside the compiled loop."""
        # C-contiguous float64 each (a copy only where a source is not): one tuple type
        # for the compiled kernel
        srcs = tuple(np.ascontiguousarray(s, dtype=np.float64) for s in sources)
        n = srcs[0].shape[0]
        for s in srcs:
            if s.ndim != 2 or s.shape != srcs[0].shape:
                raise ValueError(f"source arrays must be 2-D of one length, got shapes {[a.shape for a in srcs]}")
        nc = self.sens.size
        src_of = np.asarray(source_of, np.int64)
        col_of = np.asarray(column_of, np.int64)
        sec_of = np.full(nc, -1, np.int64) if second_of is None else np.asarray(second_of, np.int64)
        wgt = np.zeros(nc) if weight is None else np.asarray(weight, np.float64)
        if n and not self.started:
            if not all(np.isfinite(s[0]).all() for s in srcs):
                raise ValueError("non-finite sample fed to a DAQ channel")
            for c in range(nc):
                v0 = srcs[src_of[c]][0, col_of[c]]
                if sec_of[c] >= 0:
                    v0 = v0 + wgt[c] * srcs[sec_of[c]][0, col_of[c]]
                self.zi[:, :, c] = self.zi_unit * v0
            self.started = True
        m = len(range(self.phase, n, self.decimation))
        value = np.empty((m, nc))
        code = np.empty((m, nc), np.int32)
        clipped = np.empty((m, nc), np.bool_)
        # the kernel works on copies of the states and hands them back only when every
        # sample was finite: a rejected block leaves the DAQ as it was
        zi = self.zi.copy()
        state = self.noise_state.copy()
        phase = _chain(srcs, src_of, col_of, sec_of, wgt, n, self.sos, zi, self.phase, self.decimation, self.sens, self.offset,
                       self.noise, state, self.lsb_v, self.code_min, self.code_max, value, code, clipped)
        if phase < 0:
            raise ValueError("non-finite sample fed to a DAQ channel")
        self.zi, self.noise_state, self.phase = zi, state, phase
        return ChannelBlock(value, code, clipped)


_LANES = 16  # channels per pass: a compile-time width lets the section loop vectorise
_SPAN = 256  # input samples per pass: the lanes' inputs stay in L1
# fast-math without "no NaNs / no infinities": the kernel's finite check (a comparison with
# the largest double, false for a NaN or an infinity; x - x is folded to 0) must survive
_DBL_MAX = 1.7976931348623157e308
_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}


@njit(cache=True, fastmath=_FASTMATH)
def _chain(srcs, source_of, column_of, second_of, weight, n, sos, zi, phase, dec, sens, offset, noise_rms, noise_state, lsb, code_min,
           code_max, value, code, clipped):
    """The chain for one block, channel groups of ``_LANES`` at a time, ``_SPAN`` input
    samples at a time.

    Anti-alias cascade (transposed direct form II, run on the physical signal: the
    filter is linear, so the sensitivity can follow it), decimation continuing
    ``phase`` (samples to skip before the next kept one), then volts plus the noise
    floor, and the ADC: nearest code, flagged and clipped at the end codes. ``zi``
    (n_sections, 2, n_channels) and ``noise_state`` are updated in place; returns the
    new phase, or -1 when a sample was not finite (the outputs are then garbage)."""
    nc = sens.size
    ns = sos.shape[0]
    m = value.shape[0]
    lo = float(code_min)
    hi = float(code_max)
    finite = True
    new_phase = phase
    buf = np.zeros((_SPAN, _LANES))
    noise = np.zeros(((_SPAN + dec - 1) // dec + 1, _LANES))  # lane-minor, as the ADC reads it
    gain = np.zeros(_LANES)
    shift = np.zeros(_LANES)
    back = np.zeros(_LANES)
    zero = np.zeros(_LANES)
    rms = np.zeros(_LANES)
    for c0 in range(0, nc, _LANES):
        w = min(_LANES, nc - c0)
        z = np.zeros((ns, 2, _LANES))
        z[:, :, :w] = zi[:, :, c0:c0 + w]
        for c in range(w):
            k = c0 + c
            gain[c] = sens[k] / lsb[k]  # codes per engineering unit
            shift[c] = offset[k] / lsb[k] + 0.5  # the offset in codes, plus the rounding half
            back[c] = lsb[k] / sens[k]  # engineering units per code
            zero[c] = offset[k] / sens[k]  # the offset in engineering units
            rms[c] = noise_rms[k] / lsb[k]  # the noise floor in codes
        skip = phase
        j = 0
        bad = 0
        for i0 in range(0, n, _SPAN):
            span = min(_SPAN, n - i0)
            for c in range(w):
                src = srcs[source_of[c0 + c]]
                col = column_of[c0 + c]
                if second_of[c0 + c] >= 0:
                    src2 = srcs[second_of[c0 + c]]
                    g = weight[c0 + c]
                    for i in range(span):
                        v = src[i0 + i, col]
                        v2 = src2[i0 + i, col]
                        buf[i, c] = v + g * v2
                        bad += not (abs(v) <= _DBL_MAX and abs(v2) <= _DBL_MAX)  # a NaN or an infinity
                else:
                    for i in range(span):
                        v = src[i0 + i, col]
                        buf[i, c] = v
                        bad += not abs(v) <= _DBL_MAX
            # the kept samples of this span, and the noise they pick up
            kept = 0 if skip >= span else (span - 1 - skip) // dec + 1
            for c in range(w):
                if rms[c] > 0.0:
                    draw_into(noise_state, c0 + c, noise[:kept, c], rms[c])
            q0 = 0
            for i in range(span):
                for s in range(ns):
                    b0 = sos[s, 0]
                    b1 = sos[s, 1]
                    b2 = sos[s, 2]
                    a1 = sos[s, 4]
                    a2 = sos[s, 5]
                    for c in range(_LANES):
                        v = buf[i, c]
                        y = b0 * v + z[s, 0, c]
                        z[s, 0, c] = b1 * v - a1 * y + z[s, 1, c]
                        z[s, 1, c] = b2 * v - a2 * y
                        buf[i, c] = y
                if skip > 0:
                    skip -= 1
                    continue
                skip = dec - 1
                for c in range(w):
                    k = c0 + c
                    raw = np.floor(buf[i, c] * gain[c] + shift[c] + noise[q0, c])
                    q = min(max(raw, lo), hi)
                    clipped[j, k] = q != raw
                    code[j, k] = np.int32(q)
                    value[j, k] = q * back[c] - zero[c]
                j += 1
                q0 += 1
        if bad:
            finite = False
        zi[:, :, c0:c0 + w] = z[:, :, :w]
        new_phase = skip
    return new_phase if finite else -1

class DAQChannel(DAQBank):
    """A single channel (1-D in, 1-D out)."""

    def __init__(self, input_rate_hz: float, daq: DAQSettings, cal: ChannelCalibration, seed: int) -> None:
        super().__init__(input_rate_hz, daq, [cal], seed)

    def process(self, physical: NDArray[np.float64]) -> ChannelBlock:
        b = super().process(physical)
        return ChannelBlock(b.value[:, 0], b.code[:, 0], b.clipped[:, 0])


@dataclass
class DAQ:
    """Settings plus the per-channel calibrations, by channel name."""

    settings: DAQSettings = field(default_factory=DAQSettings)
    channels: dict[str, ChannelCalibration] = field(default_factory=dict)
