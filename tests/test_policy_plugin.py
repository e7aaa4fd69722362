"""Any policy in the validation: ``validate --policy module:attribute`` (and ``assess``).

Known answers: a plain-Python policy delegating to the shipped CP validates to the very
``metrics.csv`` of ``--model`` on the shipped file; the Stable-Baselines3 example's greedy
actions are SB3's own ``predict``; every bad input is one line, exit 2, nothing written.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import cyberplayer
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy import check_policy, policy_from_spec

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

PLUGIN = '''
import numpy as np
import cyberplayer
from cyberplayer.policy import ACTIONS


class Delegate:
    """Not an MLPPolicy: the shipped shadow-mode CP behind plain attributes."""

    name = "delegate"

    def __init__(self, max_neighbours=None, actions=ACTIONS):
        self._p = cyberplayer.load_policy(cyberplayer.pretrained_policy_path())
        self.max_neighbours = self._p.max_neighbours if max_neighbours is None else max_neighbours
        self.signature_inputs = self._p.signature_inputs
        self.signature_lead = self._p.signature_lead
        self.metadata = {"wraps": "pretrained_cp.pt"}
        self.actions = actions

    def q_values(self, obs):
        return self._p.q_values(obs)

    def act(self, obs, rng=None, epsilon=0.0):
        return self._p.act(obs, rng, epsilon)

    def describe(self):
        return {"kind": "Delegate", "max_neighbours": self.max_neighbours}


instance = Delegate()
NOT_A_POLICY = 42


def factory():
    return Delegate()


def failing_factory():
    raise ValueError("no model here")


def exiting_factory():
    raise SystemExit(0)


class OneSlot:
    """A CP for one neighbour slot that never accelerates."""

    max_neighbours, signature_inputs, signature_lead, actions = 1, 0, 0, ACTIONS
    metadata = {}

    def q_values(self, obs):
        q = np.zeros((np.asarray(obs).reshape(-1, 4).shape[0], 9))
        q[:, 4] = 1.0
        return q

    def act(self, obs, rng=None, epsilon=0.0):
        return np.argmax(self.q_values(obs), axis=1)

    def describe(self):
        return {"kind": "OneSlot"}


def five_actions():
    return Delegate(actions=ACTIONS[:5])


class WrongShape(Delegate):
    def q_values(self, obs):
        return np.zeros((1, 3))


class Unpicklable(Delegate):
    def __init__(self):
        super().__init__()
        self.hook = lambda: None
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):  # type: ignore[no-untyped-def]
    """A module ``cp_plugin`` importable for this test only (written to its own folder)."""
    folder = tmp_path / "plugins"
    folder.mkdir()
    (folder / "cp_plugin.py").write_text(PLUGIN)
    (folder / "cp_broken.py").write_text("raise RuntimeError('broken at import')\n")
    monkeypatch.syspath_prepend(str(folder))
    for name in ("cp_plugin", "cp_broken"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    return folder


def test_an_instance_a_factory_and_a_class_are_accepted(plugin) -> None:  # type: ignore[no-untyped-def]
    for spec in ("cp_plugin:instance", "cp_plugin:factory", "cp_plugin:Delegate"):
        p = policy_from_spec(spec)
        assert type(p).__name__ == "Delegate" and p.max_neighbours == 3
    with pytest.raises(CyberplayerError, match="'int' object is not a cyberplayer Policy"):
        check_policy(42, "x")


def test_a_plugin_policy_validates_like_the_same_model(cli, plugin, tmp_path) -> None:  # type: ignore[no-untyped-def]
    common = ["--trials", "2", "--duration", "10", "--seed", "5"]
    r = cli("validate", "--policy", "cp_plugin:factory", *common, "--out", tmp_path / "plug")
    assert r.returncode == 0, r.stderr
    assert "validated delegate (cp_plugin:factory)" in r.stdout
    model = cyberplayer.pretrained_policy_path()
    r = cli("validate", "--model", model, *common, "--out", tmp_path / "model")
    assert r.returncode == 0, r.stderr
    plug, ref = (
        (tmp_path / "plug" / "metrics.csv").read_text(),
        (tmp_path / "model" / "metrics.csv").read_text(),
    )
    assert plug == ref and plug.count("\n") > 2
    info = json.loads((tmp_path / "plug" / "summary.json").read_text())["policy"]
    assert info == {
        "kind": "Delegate",
        "max_neighbours": 3,
        "source": "cp_plugin:factory",
        "source_sha256": None,  # a plugin is no file
        "name": "delegate",
    }


def test_the_sb3_example_trains_and_validates(cli, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.delitem(sys.modules, "sb3_policy", raising=False)
    import gymnasium as gym
    import sb3_policy  # type: ignore[import-not-found]

    model = tmp_path / "dqn_cp.zip"
    sb3_policy.train(str(model), steps=300, seed=0)
    policy = check_policy(sb3_policy.SB3Policy(str(model)), "example")
    env = gym.make("cyberplayer/MirrorGame-v0")
    obs = np.array([env.reset(seed=k)[0] for k in range(8)])
    obs[:, 1::2] += np.linspace(-1, 1, 8)[:, None]  # varied velocities, so actions differ
    sb3_actions, _ = policy.model.predict(obs.astype(np.float32), deterministic=True)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(policy.act(obs), sb3_actions)
    # The command as docs/cli.md shows it (validate --policy): run from the examples folder,
    # which is searched for the module first (the console script's sys.path does not hold
    # the current folder).
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(EXAMPLES))])
    monkeypatch.delitem(sys.modules, "sb3_policy")
    monkeypatch.chdir(EXAMPLES)
    monkeypatch.setenv("SB3_DQN_MODEL", str(model))
    out = tmp_path / "val"
    r = cli(
        "validate",
        "--policy",
        "sb3_policy:make_policy",
        "--trials",
        "2",
        "--duration",
        "10",
        "--out",
        out,
    )
    assert r.returncode == 0, r.stderr
    assert sys.path[0] == str(EXAMPLES)
    assert "validated sb3-dqn (sb3_policy:make_policy)" in r.stdout
    names = {
        "metrics.csv",
        "summary.json",
        "report.md",
        "boxplots.png",
        "sample_trial.png",
        "velocity_distributions.png",
    }
    assert names <= {p.name for p in out.iterdir()}
    info = json.loads((out / "summary.json").read_text())["policy"]
    assert info == {
        "kind": "stable-baselines3 DQN",
        "name": "sb3-dqn",
        "sb3_model": str(model),
        "source": "sb3_policy:make_policy",
        "source_sha256": None,
    }
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2  # header, then CP and VT4 of 2 trials


VALIDATE = [
    (["--policy", "no_such_module_xyz:policy"], "cannot import module 'no_such_module_xyz'"),
    (["--policy", "cp_broken:policy"], "error while importing module 'cp_broken' (RuntimeError"),
    (["--policy", "cp_plugin:nothing"], "'cp_plugin' has no attribute 'nothing'"),
    (["--policy", "cp_plugin:factory.nothing"], "'cp_plugin:factory' has no attribute 'nothing'"),
    (["--policy", "cp_plugin"], "module:attribute"),
    (["--policy", "cp_plugin:NOT_A_POLICY"], "'int' object is not a cyberplayer Policy"),
    (["--policy", "cp_plugin:failing_factory"], "factory failing_factory() failed (ValueError"),
    (["--policy", "cp_plugin:exiting_factory"], "factory exiting_factory() failed (SystemExit"),
    (["--policy", "cp_plugin:five_actions"], "actions must be the game's"),
    (
        ["--policy", "cp_plugin:WrongShape"],
        "q_values of 2 observations must be finite, shape (2, 9)",
    ),
    (["--policy", "cp_plugin:factory", "--model", "{tmp}/m.pt"], "not both"),
    (["--policy", "cp_plugin:factory", "--matlab-qnet", "{tmp}/m.mat"], "not both"),
    (["--policy", "cp_plugin:factory", "--max-neighbours", "4"], "not 4"),
    (["--policy", "cp_plugin:OneSlot", "--topology", "complete"], "max_neighbours is 1"),
]
ASSESS = [
    (["--policy", "cp_plugin:OneSlot", "--topology", "complete"], "max_neighbours is 1"),
    (["--policy", "cp_plugin:Unpicklable", "--workers", "2"], "cannot be sent to worker processes"),
    (["--policy", "cp_plugin:NOT_A_POLICY"], "not a cyberplayer Policy"),
]
VALIDATE_ARGS = ["validate", "--trials", "2", "--duration", "10"]
ASSESS_ARGS = ["assess", "--blocks", "2", "--trials", "2", "--duration", "10"]
CASES = [
    *(pytest.param([*VALIDATE_ARGS, *a], w, id=f"validate:{w[:40]}") for a, w in VALIDATE),
    *(pytest.param([*ASSESS_ARGS, *a], w, id=f"assess:{w[:40]}") for a, w in ASSESS),
]


@pytest.mark.parametrize(("argv", "words"), CASES)
def test_bad_policies_are_one_line_exit_2_and_write_nothing(
    cli, plugin, tmp_path, argv, words
) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    run.mkdir()
    args = [a.replace("{tmp}", str(run)) for a in argv]
    r = cli(*args, "--out", run / "out")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (args, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert words in lines[0], (words, lines[0])
    assert list(run.iterdir()) == [], "files left behind"
