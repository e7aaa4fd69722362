"""The magnitudes of a validation's random CP actions (``random_actions``): the paper's nine
accelerations or the CP's own scaled set; greedy takes none (issue #32, item 4)."""

import json

import numpy as np
import pytest

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import VectorMirrorGame
from cyberplayer.evaluation.assessment import AssessConfig
from cyberplayer.evaluation.report import protocol_phrase
from cyberplayer.evaluation.validation import ValidationConfig, validate
from cyberplayer.learn.model_io import save_model
from cyberplayer.policy import ACTIONS, MLPPolicy

TRIALS, DURATION, SEED, EPS = 3, 10.0, 4, 0.25


def still_cp(scale: float) -> MLPPolicy:
    """A CP of action scale ``scale`` whose greedy action is always index 4 (0 units/s^2)."""
    W = [np.zeros((9, 12))]
    b = [np.where(np.arange(9) == 4, 1.0, 0.0)]
    return MLPPolicy(W, b, max_neighbours=3, actions=scale * ACTIONS, name="still")


def commanded(monkeypatch, policy, **kw) -> np.ndarray:
    """The CP accelerations of every step ``(steps, trials)`` of one validation."""
    seen: list[np.ndarray] = []
    advance = VectorMirrorGame._advance

    def spy(self, u):  # type: ignore[no-untyped-def]
        seen.append(np.array(u, dtype=float))
        return advance(self, u)

    monkeypatch.setattr(VectorMirrorGame, "_advance", spy)
    cfg = ValidationConfig(n_trials=TRIALS, duration_s=DURATION, seed=SEED, **kw)
    validate(policy, cfg)
    monkeypatch.setattr(VectorMirrorGame, "_advance", advance)
    return np.array(seen)


def expected_draws(steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The validation's exploration draws: per step ``TRIALS`` uniforms, then ``TRIALS``
    action indices, from the generator seeded ``[seed, 1]``."""
    rng = np.random.default_rng(np.random.SeedSequence([SEED, 1]))
    explore, idx = [], []
    for _ in range(steps):
        explore.append(rng.random(TRIALS) < EPS)
        idx.append(rng.integers(0, 9, size=TRIALS))
    return np.array(explore), np.array(idx)


def test_a_scaled_cp_takes_random_actions_at_the_papers_or_its_own_magnitudes(monkeypatch):
    cp = still_cp(2.0)
    paper = commanded(monkeypatch, cp, epsilon=EPS)  # the default: random_actions="paper"
    own = commanded(monkeypatch, cp, epsilon=EPS, random_actions="own")
    explore, idx = expected_draws(paper.shape[0])
    np.testing.assert_array_equal(paper, np.where(explore, ACTIONS[idx], 0.0))
    np.testing.assert_array_equal(own, np.where(explore, 2.0 * ACTIONS[idx], 0.0))
    # The paper's +-0.5 are not in the scaled set (its smallest step is 1): applied as values.
    assert {0.5, -0.5} <= set(np.unique(paper)) and not {0.5, -0.5} & set(2.0 * ACTIONS)
    assert explore.mean() == pytest.approx(EPS, abs=0.03)


def test_greedy_takes_no_random_action_and_scale_1_is_the_same_either_way(monkeypatch):
    for choice in ("paper", "own"):
        assert not commanded(monkeypatch, still_cp(2.0), epsilon=0.0, random_actions=choice).any()
    paper = commanded(monkeypatch, still_cp(1.0), epsilon=EPS)
    own = commanded(monkeypatch, still_cp(1.0), epsilon=EPS, random_actions="own")
    explore, idx = expected_draws(paper.shape[0])
    np.testing.assert_array_equal(paper, own)
    np.testing.assert_array_equal(paper, np.where(explore, ACTIONS[idx], 0.0))


def test_bad_choice_and_the_protocol_phrase():
    for make in (ValidationConfig, AssessConfig):
        with pytest.raises(CyberplayerError, match="unknown random actions 'big'; choose one"):
            make(random_actions="big")
    assert protocol_phrase(0.0, "paper").startswith("protocol greedy (epsilon 0")
    assert "the paper's magnitudes" in protocol_phrase(0.1, "paper")
    assert "the CP's own magnitudes" in protocol_phrase(0.1, "own")


def test_validate_and_assess_record_the_protocol(cli, tmp_path):
    model = save_model(tmp_path / "m.pt", still_cp(2.0), {"actions": (2.0 * ACTIONS).tolist()})
    base = ["--model", model, "--trials", "2", "--duration", "10"]
    r = cli("validate", *base, "--random-actions", "own", "--out", tmp_path / "v")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "v/summary.json").read_text())
    assert summary["config"]["random_actions"] == "own" and summary["config"]["epsilon"] == 0.1
    head = (tmp_path / "v/report.md").read_text().split("\n\n")[1]
    assert "protocol epsilon 0.1 (random actions with probability 0.1, at the CP's own" in head
    # Greedy, the shipped CP (a CP at rest greedily is degenerate: no statistics).
    quick = ["--trials", "2", "--duration", "10", "--blocks", "1", "--modes", "shadow"]
    r = cli("assess", *quick, "--epsilon", "0", "--workers", "1", "--out", tmp_path / "a")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "a/summary.json").read_text())
    assert summary["config"]["random_actions"] == "paper"
    head = (tmp_path / "a/report.md").read_text().split("\n\n")[1]
    assert "protocol greedy (epsilon 0: no random actions, as in live play)" in head
    for cmd in ("validate", "assess"):
        out = tmp_path / f"bad-{cmd}"
        r = cli(cmd, *base, "--random-actions", "big", "--out", out)
        assert r.returncode == 2 and not out.exists(), r.stderr
        assert r.stderr.count("\n") == 1 and "error:" in r.stderr and "'big'" in r.stderr
