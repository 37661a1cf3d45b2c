"""The rig's instruments fed by the solver's physical signals, block by block.

Per wheel: the dynamometer (three axes, :mod:`sensors.dynamometer`; the mass below the
sensor and the axle come from the wheel-assembly model the twin passes in, an
:class:`~sensors.dynamometer.AxleModel`) and the three 1D axle-box accelerometers; on the track: the 3D rail accelerometer over a sleeper. Every
channel then goes through the DAQ chain (:mod:`sensors.daq`). With the dynamometer's
compensation switched on, each wheel also gives the compensated force, computed from
the DAQ readings of its dynamometer and axle-box accelerometers (what a rig could do);
its clip flag marks every sample whose filter window read a clipped input.

The dynamometer's physical signal is the force through the axle: the solver's
``w{k}_axle_force`` (N x 3) where its wheel model provides it (a wheel whose flexible
modes react on the hub: then the contact force minus the rigid wheel's inertia is no
longer what the axle carries), else the contact force minus the wheel's inertia force
(exact for a rigid wheel on its axle).

The accelerometers see the body they are mounted on: the axle box's motion, not the
wheel's (their own mounting resonance, some tens of kHz for a stud-mounted IEPE
sensor, lies far above the band and is not modelled); the rail sensor sees the rail
head over its sleeper.

Processing is streaming: :meth:`Instruments.process` takes consecutive blocks of any
length and returns the same samples as one call on the whole record.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sensors.daq import DAQBank
from sensors.dynamometer import AxleModel, DynamometerParameters, InertiaCompensation, axle_model
from sensors.sensor_set import Sensor, SensorSet, default_sensor_set
from solver_bridge.rolling_parameters import WheelAssembly
from solver_bridge.schema import ParameterError


@dataclass
class InstrumentBlock:
    """One block of one instrument (all its axes) at the DAQ rate."""

    instrument: str  # e.g. "wheel1/dynamometer", "wheel1/axlebox", "track/s075/rail"
    first_sample: int
    rate_hz: float
    channels: tuple[str, ...]
    units: tuple[str, ...]
    values: NDArray[np.float64]  # (n, n_channels), engineering units
    codes: NDArray[np.int32]  # (n, n_channels); empty for derived (compensated) channels
    clipped: NDArray[np.bool_]  # (n, n_channels)

    @property
    def t0_s(self) -> float:
        return self.first_sample / self.rate_hz


def instrument_of(s: Sensor) -> str:
    if s.type == "dynamometer":
        return f"wheel{s.wheel}/dynamometer"
    if s.type == "accelerometer":
        return f"wheel{s.wheel}/axlebox"
    return f"track/s{s.sleeper:03d}/rail"


@dataclass
class _Group:
    name: str
    sensors: list[Sensor] = field(default_factory=list)


class Instruments:
    """All instruments of a sensor set, fed at the simulation rate ``input_rate_hz``.
    ``axle``: the wheel assembly as the dynamometer sees it (default: the default wheel
    model's, :func:`~sensors.dynamometer.axle_model`)."""

    def __init__(self, input_rate_hz: float, sensor_set: SensorSet | None = None,
                 dynamometer: DynamometerParameters | None = None, rail_sleeper: int = 75,
                 axle: AxleModel | None = None) -> None:
        self.set = sensor_set or default_sensor_set()
        self.dyn = dynamometer or DynamometerParameters()
        self.axle = axle or axle_model(WheelAssembly())
        self.rate = self.set.daq.sample_rate_hz
        self.groups: dict[str, _Group] = {}
        for s in self.set.sensors:
            if s.type == "rail_accelerometer" and s.sleeper != rail_sleeper:
                raise ParameterError(f"sensor {s.name!r}.location",
                                     f"the simulation records the rail at sleeper {rail_sleeper}, not {s.sleeper}")
            g = self.groups.setdefault(instrument_of(s), _Group(instrument_of(s)))
            g.sensors.append(s)
        # one DAQ (one clock, one anti-alias design) for every channel; each instrument
        # owns a contiguous slice of its channels
        self.order: list[Sensor] = []
        self.slices: dict[str, slice] = {}
        for g in self.groups.values():
            g.sensors.sort(key=lambda s: s.axis)
            self.slices[g.name] = slice(len(self.order), len(self.order) + len(g.sensors))
            self.order.extend(g.sensors)
        self._wired: tuple | None = None  # the channels' wiring to the solver's arrays, per block's keys
        self.column_of = np.array([s.axis_index for s in self.order], np.int64)
        self.bank = DAQBank(input_rate_hz, self.set.daq, [s.calibration for s in self.order], self.set.daq.noise_seed)
        # the compensation runs on both wheels' readings in one filter bank
        self.comp_wheels: list[int] = []
        self.comp_names: dict[int, tuple[str, ...]] = {}
        if self.dyn.compensation:
            for k in (1, 2):
                dyn = self.groups.get(f"wheel{k}/dynamometer")
                box = self.groups.get(f"wheel{k}/axlebox")
                if dyn is None or box is None:
                    continue
                if [s.axis for s in dyn.sensors] != ["x", "y", "z"] or [s.axis for s in box.sensors] != ["x", "y", "z"]:
                    raise ParameterError("dynamometer.compensation", f"wheel {k} needs all three dynamometer and axle-box axes")
                self.comp_wheels.append(k)
                self.comp_names[k] = tuple(s.name.replace("DYN", "DYNC", 1) if "DYN" in s.name else s.name + "_COMP"
                                           for s in dyn.sensors)
        self.comp = InertiaCompensation(self.rate, self.dyn, self.axle, len(self.comp_wheels)) if self.comp_wheels else None
        cols = lambda name: list(range(self.slices[name].start, self.slices[name].stop))  # noqa: E731
        self.comp_cols_dyn = np.array([c for k in self.comp_wheels for c in cols(f"wheel{k}/dynamometer")], np.int64)
        self.comp_cols_box = np.array([c for k in self.comp_wheels for c in cols(f"wheel{k}/axlebox")], np.int64)
        self.n_out = 0

    def _wiring(self, sig: dict[str, NDArray[np.float64]]) -> tuple[list[str], NDArray[np.int64], NDArray[np.int64],
                                                                    NDArray[np.float64]]:
        """The solver's arrays the channels read (by key) and, per channel, the index of
        its array, of a second array (-1: none) and that one's weight: the physical
        signal of each instrument (module docstring)."""
        keys: list[str] = []

        def idx(key: str) -> int:
            if key not in keys:
                keys.append(key)
            return keys.index(key)

        first, second, weight = [], [], []
        for s in self.order:
            k = s.wheel
            if s.type == "dynamometer":
                if f"w{k}_axle_force" in sig:  # the solver's own force through the axle, where it gives it
                    first.append(idx(f"w{k}_axle_force"))
                    second.append(-1)
                    weight.append(0.0)
                else:  # the rigid wheel's: contact force minus its inertia force (measured_force)
                    first.append(idx(f"w{k}_contact_force"))
                    second.append(idx(f"w{k}_wheel_centre_accel"))
                    weight.append(-self.axle.mass_below_kg)
                continue
            first.append(idx(f"w{k}_axlebox_accel" if s.type == "accelerometer" else f"rail_accel_s{s.sleeper:03d}"))
            second.append(-1)
            weight.append(0.0)
        return keys, np.array(first, np.int64), np.array(second, np.int64), np.array(weight)

    def process(self, sig: dict[str, NDArray[np.float64]]) -> list[InstrumentBlock]:
        """One block of physical signals (the solver's arrays for consecutive samples)
        -> one block per instrument at the DAQ rate."""
        out: list[InstrumentBlock] = []
        first = self.n_out
        has_axle = tuple(f"w{k}_axle_force" in sig for k in (1, 2))
        if self._wired is None or self._wired[0] != has_axle:
            self._wired = (has_axle, self._wiring(sig))
        keys, src_of, sec_of, wgt = self._wired[1]
        srcs = tuple(np.asarray(sig[key], dtype=np.float64) for key in keys)
        n_in = {s.shape[0] for s in srcs}
        if len(n_in) != 1:
            raise ValueError(f"physical signals of different lengths in one block: {sorted(n_in)}")
        res = self.bank.process_columns(srcs, src_of, self.column_of, sec_of, wgt)
        n = res.value.shape[0]
        for g in self.groups.values():
            sl = self.slices[g.name]
            out.append(InstrumentBlock(g.name, first, self.rate, tuple(s.name for s in g.sensors),
                                       tuple(s.unit for s in g.sensors), res.value[:, sl], res.code[:, sl],
                                       res.clipped[:, sl]))
        if self.comp is not None:
            f = self.comp.process_columns(res.value, self.comp_cols_dyn, self.comp_cols_box)
            if res.clipped.any() or self.comp.hist_clip.any():
                clip = self.comp.clip_window(res.clipped[:, self.comp_cols_dyn] | res.clipped[:, self.comp_cols_box])
            else:  # the usual case: nothing clipped, now or in the filter's window
                clip = np.zeros((n, self.comp_cols_dyn.size), np.bool_)
            for i, k in enumerate(self.comp_wheels):
                out.append(InstrumentBlock(f"wheel{k}/dynamometer_compensated", first, self.rate, self.comp_names[k],
                                           ("N", "N", "N"), f[:, 3 * i:3 * i + 3], np.zeros((f.shape[0], 0), np.int32),
                                           clip[:, 3 * i:3 * i + 3]))
        self.n_out += n
        return out


def passby_windows(position_m: NDArray[np.float64], sensor_arc_m: float, span_m: float,
                   circumference_m: float) -> list[tuple[int, int]]:
    """Index ranges [start, stop) where a wheel is within half a span of the sensor
    sleeper: the rig's pass-by analysis window (one span centred on the sleeper)."""
    d = (np.asarray(position_m) - sensor_arc_m + 0.5 * circumference_m) % circumference_m - 0.5 * circumference_m
    inside = np.abs(d) <= 0.5 * span_m
    edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[0::2], edges[1::2])]
