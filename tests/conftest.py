"""Shared fixtures: the published reference figures and one assembled default model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "vtrack.json"


@pytest.fixture(scope="session")
def reference() -> dict:
    if not REFERENCE.exists():
        pytest.fail(f"reference figures not found at {REFERENCE} (shared/ must sit beside the repository)")
    return json.loads(REFERENCE.read_text())


@pytest.fixture(scope="session")
def default_model():
    from solver_bridge.track_model import assemble
    from solver_bridge.track_parameters import TrackParameters

    return assemble(TrackParameters())


@pytest.fixture(scope="session")
def _session_cache(tmp_path_factory):
    # one cache for the whole session: tests never see a user's cache, but the modal
    # basis of the default track (about a minute to build) is built once, not per test
    return tmp_path_factory.mktemp("vtrack-cache")


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(_session_cache):
    # session-wide and first: a module fixture that starts `vtrack run` or simulates is set
    # up before any function-scoped fixture, and would otherwise build (or read) the
    # user's own cache - on a fresh machine a second cold basis build of a minute
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        yield


@pytest.fixture(scope="session")
def nominal_signals(_session_cache):
    """One second of the nominal rolling run (the solver's physical arrays), shared by
    the instrument tests."""
    from solver_bridge.rolling import simulate
    from twin.config import load_config

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VTRACK_CACHE", str(_session_cache))
        return simulate(load_config(None).rolling_inputs(), 1.0).arrays
