"""One twin run with a set of effects switched on: the rolling simulation with the
effects' physics (:mod:`solver_bridge.effect_run`), the sensor-side effects on the
physical signals, then the rig's instruments and DAQ chain - the same messages a
recording of the rig would hold, as a :class:`~twin.gap.record.Record`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from solver_bridge.effect_run import PhysicalRun, prepared_run, run_physics
from solver_bridge.effects import BASELINE_PUBLISHED, BASELINE_TWIN, LIBRARY, TwinChange, apply_effects, check_baseline
from solver_bridge.rolling import RollingRun
from twin.config import RigConfig
from twin.gap.record import Record, record_from_blocks

def rolling_run(cfg: RigConfig, duration_s: float, energy: bool = False) -> RollingRun:
    """The configuration's rolling run with its ``[effects]`` switched on (the solver
    backend, ``vtrack simulate`` and in-process recordings all start runs here)."""
    return prepared_run(apply_effects(cfg.rolling_inputs(), cfg.effects), duration_s, energy)


def _isolator(x: NDArray[np.float64], fs: float, f0: float, zeta: float) -> NDArray[np.float64]:
    """Base-excited mass on a spring-damper: (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2),
    bilinear transform pre-warped so the resonance stays at f0."""
    w = 2 * fs * np.tan(np.pi * f0 / fs)
    b, a = signal.bilinear([2 * zeta * w, w * w], [1.0, 2 * zeta * w, w * w], fs=fs)
    return signal.lfilter(b, a, x, axis=0)


def _resonator(x: NDArray[np.float64], fs: float, f0: float, q: float) -> NDArray[np.float64]:
    """A sensor on a mounting block: the same base-excited form, damping 1 / (2 Q)."""
    return _isolator(x, fs, f0, 0.5 / q)


def instrument_record(cfg: RigConfig, ch: TwinChange, phys: PhysicalRun, noise_seed: int | None = None,
                      source: str = "simulated", baseline: str = BASELINE_TWIN) -> Record:
    """The rig's instruments on a physical run, with the change's sensor-side effects."""
    blocks = instrument_blocks(cfg, ch, phys, noise_seed, baseline)
    return record_from_blocks(blocks, dataclasses.asdict(ch.inputs.condition), source)


def instrument_blocks(cfg: RigConfig, ch: TwinChange, phys: PhysicalRun, noise_seed: int | None = None,
                      baseline: str = BASELINE_TWIN) -> list:
    """The rig's messages (one block per instrument, positions included) for a whole run.

    ``baseline`` "twin": the configured instruments exactly as ``vtrack run`` streams
    them (:meth:`RigConfig.instruments` on the solver's own signals: the force through
    the axle, the axle box's motion); only the sensor-side effects the twin does not
    model act on the physical signals first. "published-model": the dynamometer reads
    the contact force (minus the effect's mass times the wheel's acceleration), the
    axle-box accelerometers the wheel centre (through the effect's isolator), no
    compensation."""
    from sensors.dynamometer import axle_model
    from sensors.instruments import Instruments
    from sensors.sensor_set import default_sensor_set
    from twin.rig_stream import RigStream

    check_baseline(baseline)
    a = dict(phys.arrays)
    daq = cfg.daq if noise_seed is None else dataclasses.replace(cfg.daq, noise_seed=noise_seed)
    if baseline == BASELINE_TWIN:
        if ch.dynamometer_mass_kg or ch.aba_isolation is not None:
            which = "dynamometer_inertia" if ch.dynamometer_mass_kg else "axle_box_isolation"
            raise ValueError(f"effect {which}: {LIBRARY[which].modelled_by_twin}; it acts only on the "
                             f"{BASELINE_PUBLISHED} baseline")
        ins = dataclasses.replace(cfg, daq=daq).instruments()
    else:
        for k in (1, 2):
            box = a[f"w{k}_wheel_centre_accel"]  # the box rigid with the axle
            if ch.aba_isolation is not None:
                box = _isolator(box, phys.fs_hz, *ch.aba_isolation)
            a[f"w{k}_axlebox_accel"] = box
            a.pop(f"w{k}_axle_force", None)  # the contact force minus the effect's inertia force
        sset = dataclasses.replace(default_sensor_set(), daq=daq)
        dyn = dataclasses.replace(cfg.dynamometer, compensation=False)
        axle = dataclasses.replace(axle_model(cfg.wheel), mass_below_kg=ch.dynamometer_mass_kg)
        ins = Instruments(phys.fs_hz, sset, dyn, cfg.track.layout.sensor_sleeper, axle)
    rail = f"rail_accel_s{cfg.track.layout.sensor_sleeper:03d}"
    if ch.rail_mount is not None:
        a[rail] = _resonator(a[rail], phys.fs_hz, *ch.rail_mount)
    if abs(ins.bank.decimation * ins.rate - phys.fs_hz) > 1e-6 * phys.fs_hz:
        raise ValueError(f"simulation.output_rate_hz: the instruments expect {ins.bank.decimation * ins.rate:g} Hz, "
                         f"the run gives {phys.fs_hz:g} Hz")
    stream = RigStream(ins, "gap", np.asarray(cfg.track.layout.spans_m(), float))
    return stream.blocks(a)


def twin_record(cfg: RigConfig, effects: dict[str, dict[str, float]], duration_s: float, seed: int,
                noise_seed: int | None = None, keep_physics: bool = False,
                baseline: str = BASELINE_TWIN) -> tuple[Record, PhysicalRun | None]:
    """A twin run with ``effects`` on and roughness ``seed``, its instruments those of
    ``baseline`` (see :func:`instrument_blocks`)."""
    inputs = cfg.rolling_inputs()
    inputs = dataclasses.replace(inputs, roughness=dataclasses.replace(inputs.roughness, seed=seed))
    ch = apply_effects(inputs, {**cfg.effects, **effects})
    phys = run_physics(ch, duration_s)
    rec = instrument_record(cfg, ch, phys, noise_seed if noise_seed is not None else 1000 + seed, baseline=baseline)
    return rec, (phys if keep_physics else None)
