"""The library of unmodelled effects: each a named, parameterised, switchable extension
of the twin with a prior range (the known sim-to-real gaps of the project brief's
section 5, quoted with their item numbers in ``docs/effects.md``; the item number is
kept with each).

An effect acts in one of two places:

- ``sensor``: on the signals between the physics and the DAQ (the dynamometer's own
  inertia, the axle box between wheel and accelerometer, a sensor's mounting). The
  solver is not re-run; the effect's response is exact for any parameter.
- ``physics``: on the rolling simulation (track parts re-analysed in modal space,
  wheel assembly, roughness, ring geometry); the solver is re-run.

The baseline the effects are added to is, by default, the twin as configured
(``BASELINE_TWIN``): the same rolling physics, the same instrument chain and the same
configuration that ``vtrack run`` streams and ``vtrack simulate`` computes - the
dynamometer reads the force through the axle (the wheel's inertia and its hub-riding
modes included), the axle-box accelerometers sit on the axle box body of the wheel
model. Effects that twin already models (``Effect.modelled_by_twin``) are not
candidates against it. The published-model view (``BASELINE_PUBLISHED``) is a named
preset: the dynamometer reads the contact force and the accelerometers see the wheel
centre (the box rigid with the axle), as in the study's FE model; there the two
sensor-side effects are candidates again. Both views share the physics: linear viscous
damping, a circular ring, every clip in place, the configured roughness.
:func:`apply_effects` turns a set of switched-on effects into a :class:`TwinChange`,
which :mod:`solver_bridge.effect_run` runs (and :mod:`twin.gap.twin_run` instruments).

Effects outside the library (``OUTSIDE``) exist only to test the diagnosis: data made
with them must come out "unexplained", not attributed to a library effect.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from solver_bridge.rolling import RollingInputs


@dataclass(frozen=True)
class Parameter:
    name: str
    unit: str
    lo: float
    hi: float
    doc: str = ""
    discrete: bool = False  # a sleeper number: fitted by search, not by interpolation
    off: float | None = None  # the value at which the effect does nothing (None: no such value)


@dataclass(frozen=True)
class Effect:
    name: str
    brief_item: int
    kind: Literal["sensor", "physics"]
    parameters: tuple[Parameter, ...]
    doc: str
    where: str  # where its physics says it shows: channels and band (for the report and the tests)
    # why the configured twin already has this physics ("" where it does not): such an
    # effect is a candidate only against the published-model view
    modelled_by_twin: str = ""

    def off_value(self, inputs: RollingInputs) -> float | None:
        """The (first) parameter's value at which this effect leaves the twin of
        ``inputs`` as it is: its response is zero there (None where no value does)."""
        if self.name == "wheel_damping":  # "off" is the configured wheel's own damping
            z = {m.damping_ratio for m in inputs.wheel.flexible_modes}
            return z.pop() if len(z) == 1 else None
        return self.parameters[0].off

    def check(self, theta: Mapping[str, float]) -> dict[str, float]:
        """The parameters, each inside its prior range (one-line error otherwise)."""
        out = {}
        for p in self.parameters:
            if p.name not in theta:
                raise ValueError(f"effect {self.name}: parameter {p.name!r} missing")
            v = float(theta[p.name])
            if not math.isfinite(v) or not p.lo <= v <= p.hi:
                raise ValueError(f"effect {self.name}: {p.name} = {v:g} {p.unit} outside its range "
                                 f"[{p.lo:g}, {p.hi:g}]")
            out[p.name] = v
        extra = set(theta) - {p.name for p in self.parameters}
        if extra:
            raise ValueError(f"effect {self.name}: unknown parameter {sorted(extra)[0]!r}")
        return out


@dataclass
class TwinChange:
    """What the switched-on effects do to one twin run (combined over effects)."""

    inputs: RollingInputs
    dynamometer_mass_kg: float = 0.0  # mass between contact and dynamometer (0: reads the contact force)
    aba_isolation: tuple[float, float] | None = None  # (frequency Hz, damping ratio) of the axle box on the axle
    rail_mount: tuple[float, float] | None = None  # (frequency Hz, Q) of the rail sensor's mounting
    # modal increments, built against the baseline's reduced track: f(track, model) -> (dK, dC)
    track_increments: list[Callable] = field(default_factory=list)
    zeta_scale: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None  # f(omega rad/s) -> factor
    aoa_variation: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None  # arc m -> extra AoA rad
    unclipped: tuple[int, ...] = ()  # sleepers (1-based) whose clip is missing
    rail_profile_change: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None  # arc m -> height m

    @property
    def physics_changed(self) -> bool:
        return bool(self.track_increments or self.zeta_scale or self.aoa_variation or self.unclipped
                    or self.rail_profile_change)


# --- the library ------------------------------------------------------------------------

F_REF_DAMPING_HZ = 1000.0  # where the frequency-dependent damping equals the linear model's
F_REF_RAILPAD_HZ = 100.0  # railpad stiffness as calibrated (quasi-static) at and below this
OUT_OF_ROUND_ORDER = 2  # an oval ring: two cycles of the AoA per lap

LIBRARY: dict[str, Effect] = {e.name: e for e in (
    Effect("dynamometer_inertia", 1, "sensor",
           (Parameter("mass_kg", "kg", 1.0, 6.0, "mass between the contact and the dynamometer's sensing element"),),
           "The dynamometer reads the contact force minus the inertia force of the wheel and stub axle it "
           "carries (no inertia compensation).",
           "dynamometer X/Y/Z above ~1 kHz (a transmissibility peak at the axle modes, low above ~1.5 kHz)",
           "the twin's dynamometer reads the force through the axle: the wheel's inertia (wheel.wheel_mass_kg) and "
           "its hub-riding modes are in the model"),
    Effect("axle_box_isolation", 2, "sensor",
           (Parameter("frequency_hz", "Hz", 300.0, 1500.0, "the bulky axle box bouncing on the axle's stiffness"),),
           "The axle-box accelerometers sit on a box much heavier than the wheel: they see the wheel's motion "
           "through a base-excited mass-spring (damping ratio 0.1), falling as (f_box/f)^2 above f_box.",
           "axle-box X/Y/Z above ~f_box (wheel-eigenmode peaks missing)",
           "the twin's axle box is a body of the wheel-assembly model on the axle's spring (wheel.axle_box_mass_kg, "
           "wheel.axle_bending_hz)"),
    Effect("sleeper_bolts", 3, "physics",
           (Parameter("stiffening", "1", 0.5, 4.0, "relative increase of the sleeper-to-plywood stiffness and damping", off=0.0),),
           "The bolts that hold the sleepers on the plywood act in parallel with the rubber pads: the pad layer "
           "is stiffer and damps more (modal reanalysis of the pads).",
           "Fz and rail Z at 300-700 Hz (full-track resonance up, level down)"),
    Effect("frequency_dependent_damping", 4, "physics",
           (Parameter("exponent", "1", 0.2, 1.0, "modal damping x (f / 1 kHz)^-exponent", off=0.0),),
           "Damping falls with frequency instead of staying linear-viscous: more damping below 1 kHz, less above "
           "(every track mode's damping ratio scaled).",
           "resonance peaks of all channels: lower below 1 kHz, sharper above"),
    Effect("ring_out_of_round", 5, "physics",
           (Parameter("amplitude_mrad", "mrad", 1.0, 4.0, "amplitude of the AoA variation round the ring"),
            Parameter("phase_rad", "rad", 0.0, math.pi, "where on the ring the AoA is largest (two cycles per lap)")),
           "The ring is not a circle: the wheels' angle of attack varies round it (two cycles per lap), and with it "
           "the lateral creep force.",
           "mean Fy (and Fx) along the ring: a two-per-lap variation"),
    Effect("wheel_damping", 6, "physics",
           (Parameter("damping_ratio", "1", 0.01, 0.08, "damping ratio of the wheel's flexible modes"),),
           "Friction between wheel, axle box and suspension damps the wheel's own modes far more than the "
           "steel's 0.2 %.",
           "dynamometer Y/Z at the wheel modes 2.3, 4.1-4.7, 8.1 kHz (peaks lower)"),
    Effect("missing_clip", 7, "physics",
           (Parameter("sleeper", "1", 1.0, 100.0, "the clipped sleeper whose clip is missing", discrete=True),),
           "A fastening clip is missing: that rail seat has the unclipped stiffness (modal reanalysis).",
           "Fz near 1.6-6 kHz while the wheels pass that sleeper (local on the ring)"),
    Effect("guiding_block_mass", 8, "physics",
           (Parameter("extra_mass_kg", "kg", 3.0, 15.0, "guiding-block mass beyond the twin's (wheel.guiding_block_mass_kg)",
                      off=0.0),),
           "The guiding block is heavier than the twin's (the block moves with the axle box below the suspension): "
           "more unsprung mass, lower P2.",
           "Fz (and ABA) around the P2 resonance, 100-400 Hz"),
    Effect("railpad_frequency_dependence", 9, "physics",
           (Parameter("exponent", "1", 0.03, 0.15, "fastening stiffness x (f / 100 Hz)^exponent, damping / same", off=0.0),),
           "The railpads stiffen with frequency (and damp less): each fastening is evaluated at each mode's own "
           "frequency in the modal reanalysis.",
           "Fz, rail Z at the rail-on-fastening resonance and above, 2-7 kHz (peaks up in frequency)"),
    Effect("roughness_level", 12, "physics",
           (Parameter("extra_db", "dB", 2.0, 10.0, "roughness level above the modelled one", off=0.0),),
           "The combined wheel/rail roughness is higher than modelled: more high-frequency force content.",
           "all channels, broad band where roughness drives the response (above ~300 Hz)"),
)}

OUTSIDE: dict[str, Effect] = {e.name: e for e in (
    Effect("rail_sensor_mount_resonance", 0, "sensor",
           (Parameter("frequency_hz", "Hz", 4000.0, 8000.0, "resonance of the rail sensor's mounting block"),),
           "Not in the library on purpose: the 3D rail accelerometer sits on a glued block that resonates (Q 8).",
           "rail X/Y/Z near the mount frequency"),
)}

ALL: dict[str, Effect] = {**LIBRARY, **OUTSIDE}


BASELINE_TWIN = "twin"
BASELINE_PUBLISHED = "published-model"
BASELINES = (BASELINE_TWIN, BASELINE_PUBLISHED)


def check_baseline(baseline: str) -> str:
    if baseline not in BASELINES:
        raise ValueError(f"baseline: {baseline!r} is not one of {', '.join(BASELINES)}")
    return baseline


def candidates(baseline: str = BASELINE_TWIN) -> list[str]:
    """The library effects that can explain a gap against ``baseline``: against the
    configured twin, those it does not already model."""
    check_baseline(baseline)
    return [n for n, e in LIBRARY.items() if baseline == BASELINE_PUBLISHED or not e.modelled_by_twin]


def effect(name: str) -> Effect:
    if name not in ALL:
        raise ValueError(f"unknown effect {name!r} (library: {', '.join(LIBRARY)})")
    return ALL[name]


def baseline_change(inputs: RollingInputs) -> TwinChange:
    return TwinChange(inputs=inputs)


def apply_effects(inputs: RollingInputs, effects: Mapping[str, Mapping[str, float]]) -> TwinChange:
    """The change to the baseline twin for every switched-on effect (name -> parameters)."""
    ch = TwinChange(inputs=inputs)
    for name, theta in effects.items():
        e = effect(name)
        th = e.check(theta)
        _APPLY[name](ch, th)
    return ch


# --- what each effect does -------------------------------------------------------------

def _dynamometer(ch: TwinChange, th: dict[str, float]) -> None:
    ch.dynamometer_mass_kg += th["mass_kg"]


def _axle_box(ch: TwinChange, th: dict[str, float]) -> None:
    ch.aba_isolation = (th["frequency_hz"], 0.1)


def _mount(ch: TwinChange, th: dict[str, float]) -> None:
    ch.rail_mount = (th["frequency_hz"], 8.0)


def _sleeper_bolts(ch: TwinChange, th: dict[str, float]) -> None:
    from solver_bridge.reanalysis import modal_part

    a = th["stiffening"]
    ch.track_increments.append(lambda tr, model: (a * modal_part(tr, model.K["pad"]), a * modal_part(tr, model.C["pad"])))


def _damping(ch: TwinChange, th: dict[str, float]) -> None:
    ex = th["exponent"]
    prev = ch.zeta_scale
    ch.zeta_scale = lambda w: (w / (2 * math.pi * F_REF_DAMPING_HZ)) ** (-ex) * (1.0 if prev is None else prev(w))


def _out_of_round(ch: TwinChange, th: dict[str, float]) -> None:
    amp, ph = 1e-3 * th["amplitude_mrad"], th["phase_rad"]
    circ = ch.inputs.track.layout.circumference_m
    k = 2 * math.pi * OUT_OF_ROUND_ORDER / circ
    ch.aoa_variation = lambda s: amp * np.cos(k * s - OUT_OF_ROUND_ORDER * ph)


def _wheel_damping(ch: TwinChange, th: dict[str, float]) -> None:
    w = ch.inputs.wheel
    modes = tuple(dataclasses.replace(m, damping_ratio=th["damping_ratio"]) for m in w.flexible_modes)
    ch.inputs = dataclasses.replace(ch.inputs, wheel=dataclasses.replace(w, flexible_modes=modes))


def _missing_clip(ch: TwinChange, th: dict[str, float]) -> None:
    s = int(round(th["sleeper"]))
    if s not in ch.inputs.track.layout.clipped_sleepers:
        raise ValueError(f"effect missing_clip: sleeper {s} has no clip to lose "
                         f"(clipped: {', '.join(map(str, ch.inputs.track.layout.clipped_sleepers))})")
    ch.unclipped = tuple(sorted(set(ch.unclipped) | {s}))


def _guiding_block(ch: TwinChange, th: dict[str, float]) -> None:
    w = ch.inputs.wheel
    ch.inputs = dataclasses.replace(ch.inputs, wheel=dataclasses.replace(
        w, guiding_block_mass_kg=w.guiding_block_mass_kg + th["extra_mass_kg"]))


def _railpad(ch: TwinChange, th: dict[str, float]) -> None:
    from solver_bridge.reanalysis import frequency_scaled, modal_part

    ex = th["exponent"]

    def inc(tr, model):  # noqa: ANN001, ANN202
        s = np.maximum(tr.omega / (2 * math.pi * F_REF_RAILPAD_HZ), 1.0) ** ex
        kf = modal_part(tr, model.K["fastening_clipped"] + model.K["fastening_unclipped"])
        cf = modal_part(tr, model.C["fastening_clipped"] + model.C["fastening_unclipped"])
        return frequency_scaled(kf, s), frequency_scaled(cf, 1.0 / s)

    ch.track_increments.append(inc)


def _roughness(ch: TwinChange, th: dict[str, float]) -> None:
    r = ch.inputs.roughness
    ch.inputs = dataclasses.replace(ch.inputs, roughness=dataclasses.replace(
        r, level_db_re_1um=r.level_db_re_1um + th["extra_db"]))


_APPLY: dict[str, Callable[[TwinChange, dict[str, float]], None]] = {
    "dynamometer_inertia": _dynamometer, "axle_box_isolation": _axle_box, "sleeper_bolts": _sleeper_bolts,
    "frequency_dependent_damping": _damping, "ring_out_of_round": _out_of_round, "wheel_damping": _wheel_damping,
    "missing_clip": _missing_clip, "guiding_block_mass": _guiding_block, "railpad_frequency_dependence": _railpad,
    "roughness_level": _roughness, "rail_sensor_mount_resonance": _mount,
}
