"""Shared fixtures: the read-only reference data beside the repository (may be absent)."""

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REFDATA = SHARED / "reference-data"
MARKOV_DIR = REFDATA / "cyberplayer_dqn" / "MarkovChains"
EXAMPLE_TRIAL = REFDATA / "cyberplayer_dqn" / "example_results" / "example_trial.mat"


@pytest.fixture
def markov_dir() -> Path:
    """Folder of the authors' Markov-chain models; skips the test when absent."""
    if not (MARKOV_DIR / "codebook256.mat").is_file():
        pytest.skip("../shared reference data not available")
    return MARKOV_DIR


@pytest.fixture
def example_trial() -> Path:
    """The authors' recorded validation trial; skips the test when absent."""
    if not EXAMPLE_TRIAL.is_file():
        pytest.skip("../shared reference data not available")
    return EXAMPLE_TRIAL
