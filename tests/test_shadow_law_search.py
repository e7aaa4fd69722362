"""examples/shadow_law_search.py: its Nelder-Mead search and its quiet-only random actions."""

from __future__ import annotations

import ast
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from cyberplayer.game import presets

VT4 = presets.group("validation")[-1].params
SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "shadow_law_search.py"


@pytest.fixture(scope="module")
def sls():
    spec = importlib.util.spec_from_file_location("shadow_law_search", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_search_finds_the_knobs_that_zero_the_z_statistics(sls, capsys):
    # A stand-in for a run: z statistics that vanish at Lr 2.5, cs 0.8.
    def line_of(knobs):
        z = [knobs["Lr"] - 2.5, 3 * (knobs["cs"] - 0.8), 0.0, 0.0, 0.0]
        zs = " ".join(f"{v:+.3f}" for v in z)
        return f"{json.dumps(knobs)} shadow gate 0% | x | z {zs} | n 1"

    sls.search({"Ls": 1, "Lr": 1.5, "cs": 1.0}, ["Lr", "cs"], 80, line_of)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) <= 81 and lines[-1].startswith("best ")
    best = ast.literal_eval(lines[-1][5 : lines[-1].index("}") + 1])  # the printed dict
    assert best["Lr"] == pytest.approx(2.5, abs=0.05) and best["cs"] == pytest.approx(0.8, abs=0.02)
    # Every evaluation keeps the knobs it does not search.
    assert all('"Ls": 1' in line for line in lines[:-1])


def test_quiet_random_actions_only_where_the_amplitude_is_small(sls):
    knobs = {"Ls": 0, "Lr": 0}
    noisy = sls.AnticipatingLaw(VT4, {**knobs, "qeps": 1.0, "qA": 0.05}, 10)
    plain = sls.AnticipatingLaw(VT4, knobs, 10)
    # 200 players without real neighbours (the ghost slots hold their own state): the
    # first 100 at rest (amplitude 0, below qA), the others at x = 0.3 (above it).
    n = plain.max_neighbours
    obs = np.zeros((200, 4 * n + 1))
    obs[100:, 0 : 2 * n : 2] = 0.3
    a, b = noisy.accelerations(obs), plain.accelerations(obs)
    assert np.array_equal(a[100:], b[100:])  # the moving players: the law's own actions
    assert np.mean(a[:100] != b[:100]) > 0.5  # at rest: random actions (1 in 9 agree)
    assert set(np.round(a[:100], 6)) <= set(np.round(sls.ACTIONS, 6))


def test_matched_knob_plays_the_training_codes_matched_hold_rounded(sls):
    from cyberplayer.learn.vt_player import VirtualTrainerPlayer

    law = sls.AnticipatingLaw(VT4, {"Ls": 0, "Lr": 0, "cs": 1.0, "matched": 1}, 10)
    vt = VirtualTrainerPlayer(VT4, law.max_neighbours, hold="matched")
    start = VirtualTrainerPlayer(VT4, law.max_neighbours)
    rng = np.random.default_rng(5)
    n = law.max_neighbours
    obs = np.zeros((300, 4 * n + 1))
    obs[:, 0 : 2 * n] = rng.uniform(-0.3, 0.3, (300, 2 * n))
    obs[:, 2 * n : 4 * n] = rng.uniform(-0.1, 0.1, (300, 2 * n))
    obs[:, 4 * n] = rng.uniform(-1, 1, 300)

    def rounded(u):
        return sls.ACTIONS[np.abs(u[:, None] - sls.ACTIONS[None, :]).argmin(axis=1)]

    assert np.array_equal(law.accelerations(obs), rounded(vt.accelerations(obs)))
    assert not np.array_equal(rounded(vt.accelerations(obs)), rounded(start.accelerations(obs)))


def test_random_actions_come_from_the_actions_times_emag(sls):
    law = sls.AnticipatingLaw(VT4, {"Ls": 0, "Lr": 0, "eps": 1.0, "emag": 0.25}, 10)
    law.scale = 4.0  # the law's actions x4, its random actions x4 x 0.25: the paper's nine
    obs = np.zeros((500, 4 * law.max_neighbours + 1))
    assert set(np.round(law.accelerations(obs), 9)) == set(np.round(sls.ACTIONS, 9))
