"""What a command's start-up is doing, in words for the user.

The first rolling run of a track configuration builds its modal basis (the ring's modes
to 12 kHz: about a minute, once; cached by configuration hash in ``~/.cache/vtrack`` or
``$VTRACK_CACHE``); later runs load it in about a second. A command that is about to
start a run says which of the two it is, so a long silent start is not mistaken for a
hang, and real-time factors are printed apart from that set-up.
"""

from __future__ import annotations

from pathlib import Path

from twin.config import RigConfig

BUILD_MINUTES = 1
# measured cold (2026-12-17, two-level modes): 54.5 s; the rail as head and foot beams
# (flexible web) doubles the rail's DOFs: 108.6 s
BUILD_MINUTES_FLEXIBLE_WEB = 2


def _basis_path(cfg: RigConfig) -> Path:
    from solver_bridge.track_modal import basis_path

    sim = cfg.simulation
    return basis_path(cfg.track, sim.modal_fmax_hz, sim.rail_share_min, sim.keep_all_below_hz)


def basis_cached(cfg: RigConfig) -> bool:
    """Is the modal basis of this configuration's track on disk already?"""
    return _basis_path(cfg).exists()


def setup_message(cfg: RigConfig) -> str:
    """One line: what the set-up before the first sample will do."""
    from solver_bridge.modes import cache_dir

    damped = ""
    if cfg.simulation.coupled_damping and not _damped_cached(cfg):
        damped = " and its damped modes (once, about half a minute more)"
    if basis_cached(cfg):
        return ("loading the track's modal basis from the cache" + (f", building{damped}," if damped else "")
                + " and compiling the kernel (usually under 30 s)")
    minutes = BUILD_MINUTES_FLEXIBLE_WEB if cfg.track.rail.flexible_web else BUILD_MINUTES
    when = "a minute" if minutes == 1 else f"{minutes} minutes"
    return (f"building the track's modal basis{damped} (once for this track, about {when}; "
            f"cached in {cache_dir()})")


def _damped_cached(cfg: RigConfig) -> bool:
    from solver_bridge.damped_modes import damped_cache_path

    return damped_cache_path(_basis_path(cfg)).exists()
