"""Vector fitting recovers the poles and residues of known rational functions."""

from __future__ import annotations

import numpy as np

from solver_bridge.vector_fitting import evaluate, fit_residues, relocate_poles, starting_poles


def _system(rng: np.random.Generator, n_resp: int):
    """Five damped pairs and one real pole (a mechanical receptance's shape: modes with
    damping ratios 0.5-20 %), shared by ``n_resp`` responses with their own residues."""
    f_hz = np.array([180.0, 410.0, 1100.0, 2580.0, 6270.0])
    zeta = np.array([0.2, 0.08, 0.05, 0.02, 0.005])
    w = 2 * np.pi * f_hz
    poles = np.concatenate([-zeta * w + 1j * w * np.sqrt(1 - zeta**2), [-2 * np.pi * 900.0 + 0j]])
    res = rng.normal(size=(poles.size, n_resp)) + 1j * rng.normal(size=(poles.size, n_resp))
    res[-1] = res[-1].real
    res *= np.abs(poles)[:, None]  # comparable peaks
    const = rng.normal(size=n_resp) * 0.01
    return poles, res, const


def test_relocation_finds_the_shared_poles_and_the_residues():
    rng = np.random.default_rng(3)
    poles, res, const = _system(rng, 12)
    f = np.geomspace(50.0, 12000.0, 300)
    s = 2j * np.pi * f
    H = evaluate(s, poles, res, const)
    W = 1.0 / np.abs(H)
    # started far off: evenly spread light pairs, one more than the system has
    found = relocate_poles(s, H, W, starting_poles(60.0, 10000.0, 6), n_iter=12)
    for p in poles:
        assert np.min(np.abs(found - p)) / abs(p) < 1e-6, p
    r, d = fit_residues(s, H, W, found)
    fit = evaluate(s, found, r, d)
    assert np.max(np.abs(fit - H) / np.abs(H)) < 1e-6


def test_more_poles_than_the_data_need_still_fit_noisy_responses_to_their_noise():
    rng = np.random.default_rng(4)
    poles, res, const = _system(rng, 8)
    f = np.geomspace(50.0, 12000.0, 400)
    s = 2j * np.pi * f
    H0 = evaluate(s, poles, res, const)
    noise = 1e-3
    H = H0 * (1 + noise * (rng.normal(size=H0.shape) + 1j * rng.normal(size=H0.shape)))
    W = 1.0 / np.abs(H)
    found = relocate_poles(s, H, W, starting_poles(60.0, 10000.0, 12), n_iter=8)
    assert np.all(found.real < 0), "every pole stable"
    r, d = fit_residues(s, H, W, found)
    err = np.abs(evaluate(s, found, r, d) - H0) / np.abs(H0)
    assert np.median(err) < 2 * noise and np.max(err) < 10 * noise
    # one weight shared by all responses gives the same fit where the levels are alike
    r1, d1 = fit_residues(s, H, np.mean(W, axis=1), found)
    err1 = np.abs(evaluate(s, found, r1, d1) - H0) / np.abs(H0)
    assert np.median(err1) < 3 * noise
