"""The rolling kernel's track pass alone: the diagonal modes against the damped modes.

Run: ``.venv/bin/python bench/track_pass.py`` (one core). Times one step's pass over
the track - ending the step and predicting the next for both wheels and the rail
sensor - for the default rig's kept modes with diagonal damping
(:func:`solver_bridge.time_kernel._fused`) and for its damped modes' columns
(:func:`solver_bridge.damped_kernel.fused_d`, two per complex pair), in one run, so the
ratio is not hostage to the machine's drifting pace. The rest of a step (contact solve,
wheels, knots, output) is the same for both. Prints the figures; nothing is written.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver_bridge.damped_kernel import fused_d  # noqa: E402
from solver_bridge.rolling import RollingRun  # noqa: E402
from solver_bridge.time_kernel import _fused  # noqa: E402
from twin.config import load_config  # noqa: E402

FM = {"reassoc", "contract", "nsz", "arcp"}  # advance's fast-math flags (the passes are inlined there)


@njit(fastmath=FM)
def _loop_damped(n, qp, vp, pc, rc, sensor, kn, F, res, fc):
    for _ in range(n):
        fused_d(qp, vp, pc, rc, sensor, kn[0], kn[1], 0.3, kn[2], kn[3], 0.3, kn[0], kn[1], 0.4, kn[2], kn[3], 0.4, F,
                res, fc)


@njit(fastmath=FM)
def _loop_diagonal(n, qp, vp, p11, p12, p21, p22, b0q, b0v, b1q, b1v, two_zw, omega2, sensor, kn, F, res, fc):
    for _ in range(n):
        _fused(qp, vp, p11, p12, p21, p22, b0q, b0v, b1q, b1v, two_zw, omega2, sensor, kn[0], kn[1], 0.3, kn[2],
               kn[3], 0.3, kn[0], kn[1], 0.4, kn[2], kn[3], 0.4, F, res, fc)


def main() -> None:
    inp = load_config(None).rolling_inputs()
    diag = RollingRun(dataclasses.replace(inp, simulation=dataclasses.replace(inp.simulation, settle_s=0.0)))
    print("building the damped modes (cached beside the basis after the first time)", file=sys.stderr)
    cpl = RollingRun(dataclasses.replace(inp, simulation=dataclasses.replace(inp.simulation, settle_s=0.0,
                                                                              coupled_damping=True)))
    rng = np.random.default_rng(0)
    F = np.ones((2, 3))
    res = np.zeros(20)
    n = 20000
    calls = {}
    for name, run in (("diagonal", diag), ("damped", cpl)):
        nc = run.q.size
        kn = rng.standard_normal((4, 3, nc))  # the wheels' knot shapes (the values do not matter)
        qp, vp = np.zeros(nc), np.zeros(nc)
        if name == "damped":
            fc = np.zeros(nc)
            calls[name] = (nc, lambda m, run=run, kn=kn, qp=qp, vp=vp, fc=fc: _loop_damped(
                m, qp, vp, run.pc, run.rc, run.sensor_shape, kn, F, res, fc))
        else:
            fc = np.zeros(nc)
            calls[name] = (nc, lambda m, run=run, kn=kn, qp=qp, vp=vp, fc=fc: _loop_diagonal(
                m, qp, vp, run.p11, run.p12, run.p21, run.p22, run.b0q, run.b0v, run.b1q, run.b1v, run.two_zw,
                run.omega2, run.sensor_shape, kn, F, res, fc))
    # compile and warm up both, then interleave the timed rounds: the first loop timed on a
    # cold process ran 1.6x slower than the same loop timed after another
    for _, call in calls.values():
        call(10)
        call(n)
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(5):
        for name, (_, call) in calls.items():
            t = time.perf_counter()
            call(n)
            times[name].append((time.perf_counter() - t) / n * 1e6)
    med = {name: float(np.median(v)) for name, v in times.items()}
    for name, (nc, _) in calls.items():
        print(f"{name}: {nc} columns, {med[name]:.2f} us per step (median of 5 interleaved rounds of {n}; "
              f"{min(times[name]):.2f}-{max(times[name]):.2f})")
    print(f"damped / diagonal: {med['damped'] / med['diagonal']:.2f}x; a step at the default rate is "
          f"{diag.dt * 1e6:.2f} us")


if __name__ == "__main__":
    main()
