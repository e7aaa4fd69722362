"""Synthetic participants: the hidden VT's perception (known answers against the VT's own
law), and whole pilots of a protocol over the real server and WebSockets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from cyberplayer.app.live.pilot import parse_participant, parse_participants, pilot
from cyberplayer.app.live.synthetic import HiddenVT, SyntheticParticipant
from cyberplayer.core.constants import DT, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.optimal_control import optimal_control_step
from cyberplayer.game.presets import paper_vt
from cyberplayer.io.files import read_table

PROTOCOL = """
name = "pilot-test"
seed = 3
countdown = 0.1
consent = "I agree."
[[rooms]]
name = "a"
participants = ["S01", "S02"]
[[seats]]
kind = "human"
[[seats]]
kind = "human"
[[seats]]
kind = "vt"
preset = 5
[[blocks]]
order = "fixed"
break = 0.2
conditions = [
    {topology = "complete", duration = 1.5},
    {topology = "complete", duration = 1.5, visibility = "none"},
]
"""


def _frames(vt: HiddenVT, means: list[float], t0: float = 0.0) -> None:
    """Frames one game step apart, received at once (client time = trial time)."""
    for j, m in enumerate(means):
        vt.observe(t0 + j * DT, j * DT, [m - 0.1, m + 0.1])


def test_the_hidden_vt_steps_with_its_own_law_against_the_delayed_mean() -> None:
    spec = SyntheticParticipant(paper_vt(4), delay_s=0.09)  # three game steps
    vt = HiddenVT(spec, np.random.default_rng(0))
    vt.start(0.05, 5.0)
    means = [0.01 * j for j in range(10)]
    _frames(vt, means)
    now = 9 * DT
    x, v = vt.x, vt.v
    vt.advance(1, now)
    # seen 0.09 s ago: the frame of step 6 (0.06 ahead of step 5): velocity 0.01 / DT
    m, mv = means[6], 0.01 / DT
    x1, v1 = optimal_control_step(x, v, m + DT * mv, mv, vt.v_sigma[0], spec.vt.params)
    assert vt.x == pytest.approx(float(x1), abs=1e-12)
    assert vt.v == pytest.approx(float(v1), abs=1e-12)


def test_alone_the_hidden_vt_follows_its_signature_only() -> None:
    spec = SyntheticParticipant(paper_vt(4), delay_s=0.0)
    vt = HiddenVT(spec, np.random.default_rng(1))
    vt.start(0.0, 5.0)
    for j in range(5):
        vt.observe(j * DT, j * DT, [])  # visibility "none": no other dot
    x, v = vt.x, vt.v
    vt.advance(1, 4 * DT)
    params = spec.vt.params
    alone = type(params)(omega=params.omega, theta_p=0.0, theta_s=params.theta_s, theta_v=0.0)
    x1, v1 = optimal_control_step(x, v, x, 0.0, vt.v_sigma[0], alone)
    assert (vt.x, vt.v) == pytest.approx((float(x1), float(v1)), abs=1e-12)
    assert vt.x != x  # it moves, driven by its signature


def test_participant_specs_and_their_refusals() -> None:
    spec = parse_participant("VT6:theta_p=0.4:theta_s=0.3")
    assert spec.params.theta_p == 0.4 and spec.params.theta_s == 0.3
    assert (
        spec.params.omega == paper_vt(6).params.omega and spec.name == "VT6-theta_p0.4-theta_s0.3"
    )
    assert [s.name for s in parse_participants("VT1, 2")] == ["VT1", "VT2"]
    for bad, words in [
        ("VT9", "VT1..VT7"),
        ("VT4:theta_q=1", "field one of"),
        ("VT4:theta_p=-1", ">= 0"),
        ("VT4:theta_p=nan", ">= 0"),
        ("missing.npz", "not found"),
        (" , ", "at least one"),
    ]:
        with pytest.raises(CyberplayerError, match=words):
            parse_participants(bad)
    with pytest.raises(CyberplayerError, match="delay_s"):
        SyntheticParticipant(paper_vt(4), delay_s=5.0)


def test_a_pilot_plays_the_protocol_and_the_server_records_the_hidden_vts(tmp_path: Path) -> None:
    (tmp_path / "p.toml").write_text(PROTOCOL)
    out = tmp_path / "pilot"
    run = pilot(tmp_path / "p.toml", parse_participants("VT2,VT4:theta_p=0.3"), out, delay_s=0.05)
    assert run.complete and [s["participant"] for s in run.seats] == ["S01", "S02"]
    meta = json.loads((out / "pilot.json").read_text())
    hidden = [p["vt"]["params"]["theta_p"] for p in meta["participants"]]
    assert hidden == [paper_vt(2).params.theta_p, 0.3] and meta["seed"] == 0
    assert "numpy" in meta["provenance"]
    assert "theta_p0.3" not in (out / "a" / "meta.json").read_text()  # hidden from the server
    table = read_table(out / "a" / "trajectories.csv").to_pandas()
    assert sorted(set(table.trial)) == [0, 1]
    for seat, log in enumerate(run.logs):
        assert log.consented and log.finished and set(log.trials) == {0, 1}
        seen = [set(log.trials[t].seen) for t in (0, 1)]
        assert seen == [{2}, {0}]  # the others in the first condition; nobody in the second
        for trial in (0, 1):
            rec = table[(table.trial == trial) & (table.agent == seat)].sort_values("t")
            assert len(rec) == n_steps(1.5)
            tl = log.trials[trial]
            held = dict(zip(tl.samples, tl.x, strict=True))
            ks = np.round(rec.t.to_numpy() / DT).astype(int)
            xs = rec.x.to_numpy()
            assert np.ptp(xs) > 1e-3  # it moved
            # what the server recorded is what the hidden VT was, a few steps stale at most
            gaps = [
                min((abs(x - held[j]) for j in range(k - 8, k + 1) if j in held), default=1.0)
                for k, x in zip(ks[5:], xs[5:], strict=True)
            ]
            assert np.mean(np.array(gaps) < 1e-5) > 0.9, gaps
    # fit-vt reads the room: the solo trial for the signature; the group trial too short
    from cyberplayer.pipelines.vt_fitting import read_participant

    data = read_participant(out / "a", "S02")
    assert data.seat == 1 and len(data.solo) == 1 and not data.group
    assert len(data.left_out) == 1 and data.left_out[0].startswith("trial 0: ")
    assert data.left_out[0].endswith("s, too short")
    assert [m.name for m in data.members][2] == "VT5"


def test_the_pilot_command_refuses_in_one_line(tmp_path: Path, cli) -> None:
    (tmp_path / "p.toml").write_text(PROTOCOL)
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("earlier")
    for args, words in [
        (["--participants", "VT8"], "VT1..VT7"),
        (["--out", str(tmp_path / "taken")], "already exists"),
        (["--delay", "-5"], "delay"),
    ]:
        argv = ["pilot", tmp_path / "p.toml", "--out", tmp_path / "new", *args]
        res = cli(*argv)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith("error: ") and words in res.stderr, res.stderr
        assert not (tmp_path / "new").exists()
    assert (tmp_path / "taken" / "keep.txt").read_text() == "earlier"
