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
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from solver_bridge.rolling import RollingInputs
from solver_bridge.track_parameters import Layout as TrackLayout


def ring_distance(a: Any, b: float, n: int) -> Any:  # noqa: ANN401
    """Sleepers between two sleeper numbers on a ring of ``n`` sleepers (``a`` a number:
    a float; an array of them: an array)."""
    d = np.abs(np.asarray(a, float) - b) % n
    r = np.minimum(d, n - d)
    return float(r) if r.ndim == 0 else r


@dataclass(frozen=True)
class Parameter:
    name: str
    unit: str
    lo: float
    hi: float
    doc: str = ""
    discrete: bool = False  # a sleeper number: fitted by search, not by interpolation
    off: float | None = None  # the value at which the effect does nothing (None: no such value)
    sites: Literal["", "clipped", "sleepers"] = ""  # a discrete sleeper's choices: clipped ones, or any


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
    # a local effect: where it shows in the sleeper-by-sleeper gap, as (sleepers after its
    # site, weight) pairs; None: at its own sleeper, its neighbours at half weight
    shows_at: tuple[tuple[int, float], ...] | None = None

    @property
    def local(self) -> bool:
        """Acts at one place on the ring (a sleeper parameter): located by the local gap."""
        return bool(self.parameters) and self.parameters[0].discrete

    def site_choices(self, layout: TrackLayout) -> tuple[int, ...]:
        """The sleepers (1-based) a local effect can sit at on this ring."""
        p = self.parameters[0]
        if p.sites == "clipped":
            return tuple(layout.clipped_sleepers)
        return tuple(range(1, layout.n_sleepers + 1))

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
            if p.discrete and v != round(v):
                raise ValueError(f"effect {self.name}: {p.name} = {v:g} is not a sleeper number")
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
    # Chaar & Berg's support variation: the support between sleepers as a share of that at one
    # (entered by effect_run as the equivalent irregularity, which needs the track's static flexibility)
    support_between_ratio: float | None = None

    @property
    def physics_changed(self) -> bool:
        return bool(self.track_increments or self.zeta_scale or self.aoa_variation or self.unclipped
                    or self.rail_profile_change or self.support_between_ratio is not None)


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
           (Parameter("sleeper", "1", 1.0, 100.0, "the clipped sleeper whose clip is missing", discrete=True,
                      sites="clipped"),),
           "A fastening clip is missing: that rail seat has the unclipped stiffness (modal reanalysis).",
           "Fy at sleeper passing (5-60 Hz, +1 to +3 dB) and Fz near 1.6-6 kHz while the wheels pass that sleeper "
           "(local on the ring)"),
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
    Effect("fastening_footprint", 10, "physics",
           (Parameter("length_factor", "1", 1.5, 4.0, "the fastening's effective length along the rail over the "
                      "modelled railpad's (track.fastening.pad_length_m)", off=1.0),),
           "The fastening acts over an area, not a point: the rail foot is held over the pad and the clamps' "
           "length, so the seat resists the rail's pitch (and yaw) more than the twin's 30 mm footprint does "
           "(modal reanalysis of the fastenings with the longer footprint). Point springs put the rail's "
           "characteristic frequencies up to 27 % off (BRIEF 5.10).",
           "Fz, rail Z (and Y) at the pinned-pinned and rail-on-fastening resonances, 1.5-7 kHz (peaks up in "
           "frequency)"),
    Effect("support_variation", 11, "physics",
           (Parameter("between_ratio", "1", 0.6, 0.9, "support stiffness between sleepers as a share of that "
                      "at a sleeper (Chaar & Berg: about 0.7 vertically)", off=1.0),),
           "The support the wheel sees varies between sleepers more than the twin's discrete supports give: "
           "Chaar & Berg's raised cosine of the wheel's position in the span, entered as its equivalent "
           "irregularity - the extra static deflection under the preload, P/k (1/ratio - 1) (1 - cos 2 pi x/L)/2 "
           "(vertical only: the lateral mean force is too small for its 80 % to matter).",
           "Fz, rail Z and ABA Z at the sleeper-passing frequency and its harmonics (tens of Hz), and the "
           "force along the ring at every span"),
    Effect("wheelset_flexibility", 13, "physics",
           (Parameter("frequency_hz", "Hz", 400.0, 1600.0, "the wheel rocking on the bending axle, as seen at "
                      "the tread (lateral)"),),
           "The wheelset's structure is flexible beyond the twin's wheel-on-axle springs: the wheel rocks on "
           "the bending axle, which moves the tread laterally (one more wheel mode: 1 kg at the tread, lateral, "
           "on the hub, damping 2 %); it matters most for the lateral force.",
           "dynamometer Y and axle-box Y near the mode's frequency (a new peak, 0.4-1.6 kHz)"),
    Effect("rail_dip", 0, "physics",
           (Parameter("sleeper", "1", 1.0, 100.0, "the span (after this sleeper) whose mid-span has the dip",
                      discrete=True, sites="sleepers"),
            Parameter("depth_um", "um", 10.0, 60.0, "depth of the cosine dip (30 mm long) in the rail top", off=0.0)),
           "A local defect on the ring: a rail weld or a dip in the rail top at an arc position (mid-span "
           "after the given sleeper), a cosine dip 30 mm long the wheels roll through once a lap.",
           "Fz (and rail Z) at 60-600 Hz while the wheels pass that span: the wheel's P2 response to the dip (local on the ring)",
           # the wheel's P2 response starts as it leaves the dip, nearest the next sleeper, and rings on
           shows_at=((1, 1.0), (2, 0.5))),
    Effect("lost_pad_support", 0, "physics",
           (Parameter("sleeper", "1", 1.0, 100.0, "the sleeper whose pad no longer carries it", discrete=True,
                      sites="sleepers"),),
           "A local defect on the ring: a sleeper that has lost its pad support (a hanging sleeper): its pad "
           "keeps 5 % of its stiffness and damping (modal reanalysis).",
           "Fy at sleeper passing (5-60 Hz, 2-13 dB either way) and Fz and rail Z below ~1 kHz (a softer, "
           "lower-frequency support) while the wheels pass that sleeper (local on the ring)"),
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
    from solver_bridge.reanalysis import parts_modal

    a = th["stiffening"]
    ch.track_increments.append(lambda tr, model: (a * parts_modal(tr, model, "K", ("pad",)),
                                                  a * parts_modal(tr, model, "C", ("pad",))))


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
    s = _site(ch, "missing_clip", th)
    ch.unclipped = tuple(sorted(set(ch.unclipped) | {s}))


def _guiding_block(ch: TwinChange, th: dict[str, float]) -> None:
    w = ch.inputs.wheel
    ch.inputs = dataclasses.replace(ch.inputs, wheel=dataclasses.replace(
        w, guiding_block_mass_kg=w.guiding_block_mass_kg + th["extra_mass_kg"]))


def _railpad(ch: TwinChange, th: dict[str, float]) -> None:
    from solver_bridge.reanalysis import frequency_scaled, parts_modal

    ex = th["exponent"]
    parts = ("fastening_clipped", "fastening_unclipped")

    def inc(tr, model):  # noqa: ANN001, ANN202
        s = np.maximum(tr.omega / (2 * math.pi * F_REF_RAILPAD_HZ), 1.0) ** ex
        kf = parts_modal(tr, model, "K", parts)
        cf = parts_modal(tr, model, "C", parts)
        return frequency_scaled(kf, s), frequency_scaled(cf, 1.0 / s)

    ch.track_increments.append(inc)


def _footprint(ch: TwinChange, th: dict[str, float]) -> None:
    from solver_bridge.reanalysis import modal_part
    from solver_bridge.track_model import assemble

    f = th["length_factor"]

    def inc(tr, model):  # noqa: ANN001, ANN202
        p = model.params
        m2 = assemble(dataclasses.replace(p, fastening=dataclasses.replace(
            p.fastening, pad_length_m=f * p.fastening.pad_length_m)))
        parts = ("fastening_clipped", "fastening_unclipped")
        return (modal_part(tr, sum(m2.K[q] for q in parts) - sum(model.K[q] for q in parts)),
                modal_part(tr, sum(m2.C[q] for q in parts) - sum(model.C[q] for q in parts)))

    ch.track_increments.append(inc)


def _support_variation(ch: TwinChange, th: dict[str, float]) -> None:
    ch.support_between_ratio = th["between_ratio"]


WHEELSET_MODE_MASS_KG = 1.0  # at the tread: the rocking wheel's roll inertia over the radius squared (estimate)
WHEELSET_MODE_DAMPING = 0.02


def _wheelset(ch: TwinChange, th: dict[str, float]) -> None:
    from solver_bridge.rolling_parameters import WheelMode

    w = ch.inputs.wheel
    # added on top of the tuned rig: its spring alone is tuned, the rig's modes stay put
    mode = WheelMode(th["frequency_hz"], WHEELSET_MODE_MASS_KG, WHEELSET_MODE_DAMPING, 0.0, 1.0, 0.0, 1.0,
                     tuned_alone=True)
    ch.inputs = dataclasses.replace(ch.inputs, wheel=dataclasses.replace(w, flexible_modes=(*w.flexible_modes, mode)))


RAIL_DIP_LENGTH_M = 0.03


def _site(ch: TwinChange, name: str, th: dict[str, float]) -> int:
    """The 1-based sleeper a local effect sits at, checked to be one of its sites on this ring."""
    s = int(round(th["sleeper"]))
    lay = ch.inputs.track.layout
    e = effect(name)
    if s not in e.site_choices(lay):
        if e.parameters[0].sites == "clipped":
            raise ValueError(f"effect {name}: sleeper {s} has no clip to lose "
                             f"(clipped: {', '.join(map(str, lay.clipped_sleepers))})")
        raise ValueError(f"effect {name}: sleeper {s} is not on this ring (1-{lay.n_sleepers})")
    return s


def _rail_dip(ch: TwinChange, th: dict[str, float]) -> None:
    s = _site(ch, "rail_dip", th)
    lay = ch.inputs.track.layout
    spans = np.asarray(lay.spans_m(), float)
    circ = float(spans.sum())
    centre = float(np.sum(spans[: s - 1]) + 0.5 * spans[s - 1])
    depth, length = 1e-6 * th["depth_um"], RAIL_DIP_LENGTH_M
    prev = ch.rail_profile_change

    def dip(arc):  # noqa: ANN001, ANN202
        d = np.mod(arc - centre + 0.5 * circ, circ) - 0.5 * circ
        h = np.where(np.abs(d) < 0.5 * length, -0.5 * depth * (1 + np.cos(2 * np.pi * d / length)), 0.0)
        return h + (0.0 if prev is None else prev(arc))

    ch.rail_profile_change = dip


LOST_PAD_RESIDUAL = 0.05  # share of its pad a hanging sleeper still rests on


def _lost_pad(ch: TwinChange, th: dict[str, float]) -> None:
    import scipy.sparse as sp

    from solver_bridge.reanalysis import modal_part
    from solver_bridge.track_model import node_dofs

    j = _site(ch, "lost_pad_support", th) - 1

    def inc(tr, model):  # noqa: ANN001, ANN202
        # the pads are grounded node by node: the sleeper's rows and columns are its pad alone
        mask = np.zeros(model.ndof)
        mask[np.concatenate([node_dofs(int(n)) for n in model.mesh.sleeper_nodes[j]])] = 1.0
        P = sp.diags(mask)
        a = -(1.0 - LOST_PAD_RESIDUAL)
        return a * modal_part(tr, P @ model.K["pad"] @ P), a * modal_part(tr, P @ model.C["pad"] @ P)

    ch.track_increments.append(inc)


def _roughness(ch: TwinChange, th: dict[str, float]) -> None:
    r = ch.inputs.roughness
    ch.inputs = dataclasses.replace(ch.inputs, roughness=dataclasses.replace(
        r, level_db_re_1um=r.level_db_re_1um + th["extra_db"]))


_APPLY: dict[str, Callable[[TwinChange, dict[str, float]], None]] = {
    "dynamometer_inertia": _dynamometer, "axle_box_isolation": _axle_box, "sleeper_bolts": _sleeper_bolts,
    "frequency_dependent_damping": _damping, "ring_out_of_round": _out_of_round, "wheel_damping": _wheel_damping,
    "missing_clip": _missing_clip, "guiding_block_mass": _guiding_block, "railpad_frequency_dependence": _railpad,
    "roughness_level": _roughness, "rail_sensor_mount_resonance": _mount, "fastening_footprint": _footprint,
    "support_variation": _support_variation, "wheelset_flexibility": _wheelset, "rail_dip": _rail_dip,
    "lost_pad_support": _lost_pad,
}
