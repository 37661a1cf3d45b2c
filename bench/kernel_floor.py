"""The floor of a modal time step: what the rolling kernel's pass over the track modes
costs when everything but the irreducible work is taken out.

Run: ``.venv/bin/python bench/kernel_floor.py`` (one core). Writes the "Rolling kernel
floor (issue 3)" section of BENCHMARKS.md.

The irreducible work of modal superposition with moving contacts, per mode and step:
the modal force from the two wheels' three force components (six shape values), the
mode's 2x2 propagator with the force term, and the six contact displacements read back
(six more products). The floor loop does only that, on the default model's own
propagators and knot shapes, with the shapes held fixed: no interpolation between knots,
no rail sensor, no velocities for the creep, no energy account, no contact solve, no
wheel model, no knots passed, no output. Its time per step is therefore a lower bound
for any kernel that steps these modes at this rate; a real-time factor above
``1 / (floor x step rate)`` is out of reach for the exact model on this core, whatever
the code. A second loop adds the one thing a moving contact cannot do without, the
shapes interpolated between the two knots either side of each wheel (held shapes would
jump at every knot passed, a line at the knot-passing frequency). Each measured three
ways: numba as it compiles for this CPU (256-bit vectors), with 512-bit vectors
forced, and in single precision with 512-bit vectors.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STEPS = 20000  # steps per timing (0.39 s simulated at 51.2 kHz)


def _floor_loop(interpolate: bool):
    """The floor loop; ``interpolate`` is frozen into the compiled code (numba takes a
    closure's value as a constant): without it each wheel's place between its knots is
    0, the fast-math build drops the second knot's shapes, and the loop reads only S."""
    from numba import njit

    @njit(fastmath=True)
    def floor(nsteps, q, v, p11, p12, p21, p22, bq, bv, S, T, F, out):
        s0, s1, s2, s3, s4, s5 = S[0], S[1], S[2], S[3], S[4], S[5]
        t0, t1, t2, t3, t4, t5 = T[0], T[1], T[2], T[3], T[4], T[5]
        for i in range(nsteps):
            # the force changes every step, as the contact's does
            f0 = F[0] * (1.0 + 1e-6 * i)
            f1, f2, f3, f4, f5 = F[1], F[2], F[3], F[4], F[5]
            # each wheel's place between its two knots
            a0 = (i % 7) / 7.0 if interpolate else 0.0
            a1 = ((i + 3) % 7) / 7.0 if interpolate else 0.0
            u0 = u1 = u2 = u3 = u4 = u5 = 0.0
            for m in range(q.size):
                h0 = s0[m] + a0 * (t0[m] - s0[m])
                h1 = s1[m] + a0 * (t1[m] - s1[m])
                h2 = s2[m] + a0 * (t2[m] - s2[m])
                h3 = s3[m] + a1 * (t3[m] - s3[m])
                h4 = s4[m] + a1 * (t4[m] - s4[m])
                h5 = s5[m] + a1 * (t5[m] - s5[m])
                f = h0 * f0 + h1 * f1 + h2 * f2 + h3 * f3 + h4 * f4 + h5 * f5
                qm = q[m]
                vm = v[m]
                qn = p11[m] * qm + p12[m] * vm + bq[m] * f
                vn = p21[m] * qm + p22[m] * vm + bv[m] * f
                q[m] = qn
                v[m] = vn
                u0 += h0 * qn
                u1 += h1 * qn
                u2 += h2 * qn
                u3 += h3 * qn
                u4 += h4 * qn
                u5 += h5 * qn
            out[0] += u0 + u1 + u2 + u3 + u4 + u5
        return out

    return floor


def measure(dtype: str, counts: list[int]) -> dict:
    """Time the floor loop on the default model's first ``n`` modes for each count;
    returns us per step (minimum of 5 timings) per count."""
    from solver_bridge.rolling import RollingRun
    from twin.config import load_config

    run = RollingRun(load_config(None).rolling_inputs())
    dt = np.dtype(dtype)
    c = lambda a, n: np.ascontiguousarray(a[..., :n], dtype=dt)  # noqa: E731
    # (wheel, direction, mode) at each wheel's current knot and the next one
    here, there = run.knots[:, 0], run.knots[:, 1]
    res = {"modes": int(run.omega2.size), "step_s": float(run.dt), "us_per_step": {}, "us_per_step_interp": {}}
    F = np.array([-300.0, -100.0, 6000.0, -300.0, -100.0, 6000.0])
    floor_fixed, floor_interp = _floor_loop(False), _floor_loop(True)
    for n in counts:
        S = c(here.reshape(6, -1), n)
        T = c(there.reshape(6, -1), n)
        for key, fn in (("us_per_step", floor_fixed), ("us_per_step_interp", floor_interp)):
            args = (np.zeros(n, dt), np.zeros(n, dt), c(run.p11, n), c(run.p12, n), c(run.p21, n),
                    c(run.p22, n), c(run.b0q, n), c(run.b0v, n), S, T, F, np.zeros(1))
            fn(10, *args)
            ws = []
            for _ in range(5):
                t = time.perf_counter()
                fn(STEPS, *args)
                ws.append(time.perf_counter() - t)
            if not np.isfinite(args[0]).all():
                raise SystemExit("kernel_floor: modal states not finite - the propagators are wrong")
            res[key][str(n)] = min(ws) / STEPS * 1e6
    return res


def _child(variant: str, counts: list[int]) -> dict:
    env = dict(os.environ)
    dtype = "float32" if variant == "f32-512" else "float64"
    if variant != "f64-256":
        import llvmlite.binding as ll

        ll.initialize_native_target()
        env["NUMBA_CPU_FEATURES"] = ll.get_host_cpu_features().flatten() + ",-prefer-256-bit"
    out = subprocess.run([sys.executable, __file__, "--child", dtype, ",".join(map(str, counts))], env=env,
                         cwd=ROOT, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.child[0], [int(n) for n in args.child[1].split(",")])))
        return
    from benchmarks_md import publish

    probe = _child("f64-256", [200])
    n_all = probe["modes"]
    counts = [200, 400, 800, n_all]
    rate = 1.0 / probe["step_s"]
    budget10 = 1e6 / (10 * rate)
    variants = {"f64-256": "double, 256-bit vectors (numba's default here)",
                "f64-512": "double, 512-bit vectors forced",
                "f32-512": "single, 512-bit vectors forced"}
    results = {v: _child(v, counts) for v in variants}
    lines = [
        "## Rolling kernel floor (issue 3)",
        "",
        f"Command: `.venv/bin/python bench/kernel_floor.py` on {platform.machine()}, one core, Python "
        f"{platform.python_version()}. The floor loop does only the irreducible work per mode and step - modal force "
        "from the two wheels' three force components, the 2x2 propagator with its force term, six contact "
        "displacements read back - on the default model's propagators and knot shapes, with the shapes fixed or "
        "interpolated between two knots (no sensor, creep velocities, contact solve, wheels, knots or output). Minimum of 5 timings of "
        f"{STEPS} steps.",
        "",
        f"Step rate {rate:.0f} Hz: 10x real time leaves {budget10:.2f} us per step for everything, 50x "
        f"{budget10 / 5:.2f} us.",
        "",
        "| loop | " + " | ".join(f"{n} modes" for n in counts) + " | ns per mode at "
        f"{n_all} | ceiling on the real-time factor at {n_all} modes |",
        "|---|" + "---|" * (len(counts) + 2),
    ]
    for key, what in (("us_per_step", "shapes fixed"), ("us_per_step_interp", "shapes interpolated between two knots")):
        for v, label in variants.items():
            us = results[v][key]
            t_all = us[str(n_all)]
            lines.append(f"| {what}; {label} | " + " | ".join(f"{us[str(n)]:.2f} us" for n in counts)
                         + f" | {t_all / n_all * 1e3:.2f} | {1e6 / (t_all * rate):.1f}x |")
    best = min(r["us_per_step"][str(n_all)] for r in results.values())
    best_i = min(r["us_per_step_interp"][str(n_all)] for r in results.values())
    lines += [
        "",
        f"The fastest floor at {n_all} modes is {best:.2f} us per step against the {budget10:.2f} us that 10x allows "
        f"for the whole step, {best_i:.2f} us with the interpolation between knots that a moving contact needs (held "
        "shapes would jump at every knot, a line at the knot-passing frequency); the real kernel adds the rail sensor, "
        "the creep velocities, the contact solve, the wheel models, the knots and the output on top "
        "(`bench/rolling.py`).",
    ]
    publish(lines)


if __name__ == "__main__":
    main()
