"""Parameters of the rolling simulation: wheel assembly, contact, roughness, condition.

Published figures (BRIEF sections 1 and 3) are the defaults where they exist; the
rest (masses of the axle box and guiding block, bearing and guide stiffness, wheel
modal masses) are engineering estimates for a 130 mm wheel in a bulky steel axle box,
marked as such in their docs. All SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from solver_bridge.schema import ParameterError, param


@dataclass(frozen=True)
class OperatingCondition:
    """The rig's test condition (nominal: BRIEF section 1)."""

    preload_n: float = param(4500.0, unit="N", lo=0.0, hi=7500.0, doc="static vertical wheel load (weight included)")
    speed_m_per_s: float = param(13.0 / 3.6, unit="m/s", lo=0.0, hi=40.0 / 3.6, doc="rolling speed, up to 40 km/h")
    angle_of_attack_rad: float = param(
        0.002, unit="rad", lo=-math.radians(2.0), hi=math.radians(2.0), doc="about the vertical axis, within +-2 degrees"
    )
    braking_torque_nm: float = param(23.0, unit="N m", lo=-200.0, hi=200.0, doc="positive brakes, negative drives")
    friction_coefficient: float = param(0.35, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class WheelMode:
    """One flexible wheel mode seen at the contact: frequency, modal mass referred to
    the contact point, damping ratio and the mode's direction at the contact (x, y, z).

    The mode is a rim mass on a spring that deflects along its direction relative to the
    hub. ``hub_coupling`` says how much of the rim mass rides on the hub: 1 for a mode
    whose rim motion has a net momentum along its direction (no nodal diameter: the hub
    moves axially against the rim), so its elastic reaction passes through the axle and
    the dynamometer into the axle box, as on the rig; 0 for a mode with nodal diameters
    (cos n theta round the rim has no net momentum: one diameter rocks the hub - a
    moment, which the model's hub does not carry and a force dynamometer does not read;
    two or more are self-equilibrated). ``frequency_hz``
    is the mode's frequency in the whole assembly (wheel on its axle in the axle box, no
    contact): the spring is tuned to it (``solver_bridge.wheel_assembly``).
    """

    frequency_hz: float = param(2337.0, unit="Hz", lo=10.0, hi=50e3)
    modal_mass_kg: float = param(1.0, unit="kg", lo=0.0, lo_open=True, hi=100.0)
    damping_ratio: float = param(0.002, lo=0.0, hi=0.5)
    direction_x: float = param(0.0, lo=-1.0, hi=1.0)
    direction_y: float = param(1.0, lo=-1.0, hi=1.0)
    direction_z: float = param(0.0, lo=-1.0, hi=1.0)
    hub_coupling: float = param(1.0, lo=0.0, hi=1.0, doc="share of the rim mass riding on the hub (see above)")
    tuned_alone: bool = param(
        False,
        doc="a mode added on top of a tuned assembly (the gap library's wheelset_flexibility): its own spring "
            "alone is tuned to its frequency, with the other springs as the assembly's own fit leaves them, so "
            "the other modes keep their frequencies and the added one moves continuously with its own; false: "
            "tuned jointly with the others (the published modes)")

    def _check(self, prefix: str) -> None:
        if math.hypot(self.direction_x, self.direction_y, self.direction_z) < 1e-6:
            raise ParameterError(prefix + "direction_z", "the mode direction must not be zero")


def _default_modes() -> tuple[WheelMode, ...]:
    # Published frequencies (Zhang et al. 2024, wheel modal analysis). Directions: the
    # nodal-diameter modes of a thin web are axial (lateral at the tread) with some
    # radial component at the contact, off the web's mid-plane; modal masses at the
    # tread are estimates (a fraction of the 3 kg disc). The published rig's reading:
    # each mode on a clamped hub, its reaction not carried by the hub (hub_coupling 0);
    # the calibrated rig puts the 1-nodal-circle, 0-diameter mode on the hub (the only
    # one with a net axial momentum) with smaller rim masses (twin/config/calibrated.toml).
    return (
        WheelMode(2337.0, 1.0, 0.002, 0.0, 0.94, 0.34, 0.0),  # 0 nodal circles, 1 nodal diameter
        WheelMode(4143.0, 0.8, 0.002, 0.0, 0.94, 0.34, 0.0),  # 0NC/2ND, one of the split pair
        WheelMode(4671.0, 0.8, 0.002, 0.0, 0.94, 0.34, 0.0),  # 0NC/2ND, the other
        WheelMode(8127.0, 0.6, 0.002, 0.0, 0.6, 0.8, 0.0),  # 1 nodal circle, 0 nodal diameters
    )


@dataclass(frozen=True)
class WheelAssembly:
    """Wheel, axle box and guiding block on the primary suspension.

    Bodies: the axle box (with its bearings and the dynamometer housing) is bolted to
    the guiding block; the two move together on the guiding shafts under the primary
    suspension (BRIEF 1) - one rigid body of ``axle_box_mass_kg + guiding_block_mass_kg``.
    The wheel with its stub axle sits in the box on the axle through the dynamometer;
    the axle's bending gives the published 1235 Hz "axle bending" mode, and above it the
    heavy box no longer follows the wheel - the physics behind ABA seeing little above
    1 kHz. Everything below the primary suspension is the unsprung mass of P2.

    Every frequency here is the assembly's own (free of the rail, the box on its
    suspension and guides): the axle and wheel-mode springs are tuned so that the
    assembly's eigenfrequencies are the published ones (``wheel_assembly_model``).
    """

    wheel_diameter_m: float = param(0.130, unit="m", lo=0.05, hi=0.5)
    suspension_stiffness_n_per_m: float = param(230e3, unit="N/m", lo=0.0, hi=1e9, lo_open=True)
    suspension_damping_ns_per_m: float = param(100.0, unit="N s/m", lo=0.0, hi=1e6)
    wheel_mass_kg: float = param(
        3.5, unit="kg", lo=0.0, lo_open=True, hi=100.0,
        doc="wheel and stub axle, all of it below the dynamometer (estimate: a 130 mm steel wheel cut from a "
            "railway wheel, 3 kg, and its stub axle); the flexible modes' modal masses are shares of it",
    )
    wheel_spin_inertia_kg_m2: float = param(
        0.0075, unit="kg m^2", lo=0.0, lo_open=True, hi=10.0, doc="about the axle, wheel and brake rotor (estimate)"
    )
    axle_box_mass_kg: float = param(
        12.0, unit="kg", lo=0.0, lo_open=True, hi=500.0,
        doc="axle box with bearings and the dynamometer housing (estimate: a steel box for two bearings of a "
            "20-25 mm axle)",
    )
    guiding_block_mass_kg: float = param(
        0.0, unit="kg", lo=0.0, hi=500.0,
        doc="the guiding block that carries the axle box on the two guiding shafts (not published; the study "
            "attributes the rig's low P2 to it: fitted to the measured P2 band in the calibrated rig)",
    )
    axle_bending_hz: float = param(
        1235.0, unit="Hz", lo=50.0, hi=20e3, doc="published; the assembly's x and z wheel-on-axle mode"
    )
    axle_bending_damping_ratio: float = param(0.02, lo=0.0, hi=0.5)
    axle_lateral_hz: float = param(1800.0, unit="Hz", lo=50.0, hi=20e3, doc="wheel on the axle laterally (estimate)")
    guide_stiffness_n_per_m: float = param(
        2e7, unit="N/m", lo=0.0, lo_open=True, hi=1e10, doc="guiding shafts, axle box to main beam in x and y (estimate)"
    )
    guide_damping_ns_per_m: float = param(2e3, unit="N s/m", lo=0.0, hi=1e7)
    # true: the frequencies above are the whole assembly's eigenfrequencies (the springs
    # are tuned to them; the calibrated rig); false: each oscillator alone - the wheel on
    # its axle against a clamped box, each mode on a clamped hub (k = m (2 pi f)^2; the
    # published rig's reading)
    frequencies_of_assembly: bool = False
    flexible_modes: tuple[WheelMode, ...] = field(default_factory=_default_modes)

    @property
    def wheel_radius_m(self) -> float:
        return 0.5 * self.wheel_diameter_m

    @property
    def box_mass_kg(self) -> float:
        """The body on the guides and the suspension: axle box and guiding block."""
        return self.axle_box_mass_kg + self.guiding_block_mass_kg

    @property
    def unsprung_mass_kg(self) -> float:
        """Everything below the primary suspension (the mass of P2)."""
        return self.wheel_mass_kg + self.box_mass_kg

    def _check(self, prefix: str) -> None:
        share = sum(m.modal_mass_kg * m.hub_coupling for m in self.flexible_modes)
        if share >= self.wheel_mass_kg:
            raise ParameterError(prefix + "flexible_modes",
                                 f"the modal masses ({share:g} kg) must be a share of wheel_mass_kg ({self.wheel_mass_kg:g} kg)")


@dataclass(frozen=True)
class ContactParameters:
    """Wheel-rail contact: geometry and the creep law (see ``solver_bridge.contact``).

    Which parameter fixes which measured force (BRIEF 1: mean Fx about 230 N at 23 N m,
    mean Fy about 100 N at 2 mrad AoA):

    - Fx is fixed by the braking torque alone, through ``torque_transmission_ratio``:
      in the steady state the wheel's spin balances, so Fx = ratio * T / r whatever the
      creep law (the law only sets the creepage that carries it): 0.65 * 23 / 0.065 =
      230 N.
    - Fy is fixed by ``creep_reduction_factor``: nothing balances it but the guides, so
      it is the creep law's answer to the lateral creepage (the AoA) and the ring's
      spin (1/R = 0.5 1/m, pushing the wheel outwards), saturated together with Fx.

    The fit (``solver_bridge.rolling.steady_contact``, the state every run starts from;
    checked by tests/test_contact.py): at the nominal condition and the model's
    materials (Poisson 0.3: Kalker c11 4.01, c22 3.27, c23 1.13 at a/b = 0.665), Kalker's
    clean contact gives f22 = 0.49 MN and f23 = 233 N m, i.e. 985 N from the AoA and
    116 N from the spin before saturation - about 11 times the reported force. The
    reduction that gives a steady |Fy| of 100 N with Fx = 230 N is 0.0961 (0.096 gives
    99.9 N; the spin's share is about 10 N). The AoA alone would need 0.107: the
    spin lowers the fitted factor by about 10 %.
    """

    rail_crown_radius_m: float = param(
        0.12, unit="m", lo=0.005, hi=10.0, doc="chosen so Hertz gives the published 1.15 GPa at 4500 N"
    )
    creep_reduction_factor: float = param(
        0.096,
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="initial creep slope / Kalker's clean elastic one, for all of f11, f22, f23; fitted so the steady "
        "lateral force at the nominal condition (2 mrad AoA plus the ring's spin, 230 N of Fx) is the reported "
        "~100 N: 0.096. Physically the initial-slope reduction of real surfaces (contamination, roughness, "
        "oxide and third-body layers; Polach's reduction for real surfaces lies between about 0.1 and 1), "
        "and it also absorbs any error in the set 2 mrad (Fy is proportional to the factor times the AoA's "
        "and the spin's creepage: a true AoA of 1 mrad would need about twice the factor)",
    )
    torque_transmission_ratio: float = param(
        0.65,
        lo=0.0,
        hi=1.0,
        doc="share of the set torque reaching the wheel; fixes the steady Fx = ratio * T / r (force balance of the "
        "wheel's spin): 23 N m gives the reported ~230 N at r = 65 mm only with ~0.65",
    )


@dataclass(frozen=True)
class Roughness:
    """Combined wheel and rail roughness: synthetic (seeded) or a measured CSV profile."""

    level_db_re_1um: float = param(
        -5.0, unit="dB re 1 um", lo=-60.0, hi=40.0, doc="1/3-octave band level at 0.1 m wavelength (estimate: ground rig rail)"
    )
    slope_db_per_decade: float = param(15.0, unit="dB/decade", lo=-10.0, hi=40.0, doc="fall of the band level towards short wavelengths")
    shortest_wavelength_m: float = param(0.001, unit="m", lo=1e-4, hi=0.1)
    longest_wavelength_m: float = param(0.5, unit="m", lo=0.01, hi=12.0)
    seed: int = 0
    profile_csv: str = ""
    contact_filter: bool = True
    joint_dip_m: float = param(5e-5, unit="m", lo=0.0, hi=0.005, doc="depth of the rail-top dip at each joint")
    joint_dip_length_m: float = param(0.02, unit="m", lo=0.001, hi=0.5, lo_open=True)


@dataclass(frozen=True)
class Simulation:
    """Time integration and output settings."""

    output_rate_hz: float = param(51200.0, unit="Hz", lo=1000.0, hi=1e6)
    steps_per_sample: int = param(1, lo=1, hi=64, doc="integration sub-steps per output sample")
    modal_fmax_hz: float = param(12000.0, unit="Hz", lo=500.0, hi=20000.0, doc="highest track mode kept")
    lump_above_hz: float = param(
        0.0, unit="Hz", lo=0.0, hi=20000.0,
        doc="track modes above this are lumped into a few oscillators per contact (solver_bridge.lumping; about 1.4x "
            "faster at 1000 or 2000 Hz; at 2000 Hz every force band within 1 dB of the exact modes, at 1000 Hz Fx "
            "0.6-2 kHz 2.7 dB high; the rail sensor 2-7 dB off above 3 kHz); 0: every mode exact")
    rail_share_min: float = param(
        0.02, lo=0.0, hi=1.0, doc="modes whose kinetic energy in the rail is below this share are dropped"
    )
    keep_all_below_hz: float = param(
        0.0, unit="Hz", lo=0.0, hi=20000.0,
        doc="modes below this are kept whatever their rail share: the sleepers' own motions on the pads (155 modes "
            "below 400 Hz on the default rig) that the longitudinal receptance near 160 Hz needs (bench/modal_track.py); "
            "0: the rail share alone decides")
    settle_s: float = param(0.01, unit="s", lo=0.0, hi=10.0, doc="run-in discarded before output (after the static start)")
    start_arc_m: float = param(0.0, unit="m", lo=0.0, hi=1e3, doc="wheel 1 start, arc from sleeper 1")
    coupled_damping: bool = param(
        False,
        doc="step the track's damped (complex) modes, the pads' and fastenings' non-proportional damping kept "
            "(solver_bridge.damped_kernel), instead of the modal damping matrix's diagonal: the rolling track's "
            "receptance then follows the direct solve the hammer calibration uses (bench/modal_track.py), at about "
            "twice the kernel's cost; needs lump_above_hz = 0")

    def _check(self, prefix: str) -> None:
        if self.coupled_damping and self.lump_above_hz > 0.0:
            raise ParameterError(f"{prefix}coupled_damping",
                                 "the damped modes are stepped exactly: set lump_above_hz = 0 to use them")
