"""Shared fixtures: the repository root, the shared/ material (skipped when absent), small scans."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _find_shared() -> Path | None:
    env = os.environ.get("HELMETCAM_SHARED")
    for cand in ([Path(env)] if env else []) + [REPO.parent / "shared", REPO.parent.parent / "shared"]:
        if (cand / "README.md").is_file():
            return cand
    return None


@pytest.fixture(scope="session")
def repo_dir() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The read-only shared/ folder beside the repo; tests using it skip when it is absent."""
    d = _find_shared()
    if d is None:
        pytest.skip("shared/ material (real scan, reference programs, URDFs) is not beside this checkout")
    return d


@pytest.fixture(scope="session")
def small_hemisphere_scan():
    """A small synthetic hemisphere scan (60k points) with ground truth, simulated once per session."""
    from helmetcam.synth import SynthOptions, simulate
    return simulate(SynthOptions(shape="hemisphere", seed=3, n_points=60_000, n_markers=8))


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
