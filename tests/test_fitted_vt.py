"""A fitted VT (``fit-vt``'s ``vt.json``) as a player: simulate/validate/assess ``--vt``,
``train --target vt.json``, serve's VT seats, and its bad inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.presets import paper_vt


def write_vt(folder: Path, signature: Path, **params: object) -> Path:
    """A ``vt.json`` in ``folder`` with VT4's parameters (``params`` overriding), its
    signature a copy of ``signature``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "signature.npz").write_bytes(signature.read_bytes())
    p4 = paper_vt(4).params.as_dict()
    doc: dict[str, object] = {
        k: {"estimate": params.get(k, p4[k]), "ci90": [0.0, 1.0], "identified": False}
        for k in ("omega", "theta_p", "theta_s", "theta_v")
    }
    doc["fixed"] = {k: p4[k] for k in ("eta", "alpha", "beta", "gamma")}
    doc["signature"] = "signature.npz"
    doc["participant"] = "P7"
    (folder / "vt.json").write_text(json.dumps(doc))
    return folder / "vt.json"


@pytest.fixture(scope="module")
def sig(tmp_path_factory: pytest.TempPathFactory, person_signature) -> Path:  # type: ignore[no-untyped-def]
    return Path(person_signature(tmp_path_factory.mktemp("sig") / "person.npz"))


def test_load_vt_reads_parameters_signature_and_folder(tmp_path, sig):
    from cyberplayer.game.fitted_vt import load_vt

    path = write_vt(tmp_path / "fit", sig, omega=0.6, theta_s=0.12)
    for given in (path, tmp_path / "fit"):  # a folder stands for its vt.json
        vt = load_vt(given)
        assert vt.name == "VT-P7"
        assert vt.params.omega == 0.6 and vt.params.theta_s == 0.12
        assert vt.params.theta_p == paper_vt(4).params.theta_p
        assert vt.signature.name == "person"  # the fitted signature, not VT4's built-in
    # the training configuration carries it; the target's signature is then the VT's
    from cyberplayer.learn.dqn import preset, training_members

    cfg = preset("closed_loop", target_vt=str(path), group="5,6,7,4", max_neighbours=3)
    assert cfg.game.target_signature == str(tmp_path / "fit" / "signature.npz")
    assert training_members(cfg)[-1].params.omega == 0.6
    with pytest.raises(CyberplayerError, match=r"target_vt must be a vt\.json file"):
        preset("closed_loop", target_vt=5)
    # a Group carries it by seat, and round-trips
    from cyberplayer.game.group import Group

    g = Group.parse("5,4,4", vts=[f"VT4={path}"])
    assert [v.name for v in g.vt_specs()] == ["VT5", "VT-P7", "VT-P7"]
    assert Group.from_dict(g.to_dict()) == g and g.describe()["vts"] == {
        "#2": str(path),
        "#3": str(path),
    }
    assert "vts" not in Group.parse("5,4").to_dict()  # groups without: as they were
    # one reader: the pipelines' name is the game layer's function
    from cyberplayer.pipelines import vt_fitting

    assert vt_fitting.load_vt is load_vt


def test_a_vt_json_of_vt4s_parameters_plays_bit_identically_to_vt4(tmp_path, sig, cli):
    """VT4 with the signature of a file (``--signature``) and the fitted VT holding VT4's
    parameters and that file (``--vt``): the same seed, the same trajectories."""
    from cyberplayer.io.files import read_trajectories

    vt = write_vt(tmp_path / "fit", sig)
    common = ["simulate", "--members", "5,6,7,4", "--trials", "2", "--duration", "6"]
    common += ["--seed", "11", "--no-progress"]
    a = cli(*common, "--signature", f"#4={sig}", "--out", tmp_path / "a")
    b = cli(*common, "--vt", f"VT4={vt}", "--out", tmp_path / "b")
    c = cli(*common, "--vt", f"#4={tmp_path / 'fit'}", "--out", tmp_path / "c")
    assert a.returncode == b.returncode == c.returncode == 0, (a.stderr, b.stderr, c.stderr)
    ta, tb, tc = (read_trajectories(tmp_path / d / "trajectories.csv") for d in "abc")
    assert (ta["x"] == tb["x"]).all() and (ta["x"] == tc["x"]).all()
    assert (ta["v"] == tb["v"]).all()
    # and another parameter is another player (the parameters do reach the simulation)
    d = write_vt(tmp_path / "fit2", sig, theta_p=0.3)
    r = cli(*common, "--vt", f"#4={d}", "--out", tmp_path / "d")
    assert r.returncode == 0, r.stderr
    td = read_trajectories(tmp_path / "d" / "trajectories.csv")
    assert not (td["x"][:, 3] == ta["x"][:, 3]).all()  # (trials, agents, samples)
    meta = json.loads((tmp_path / "d" / "meta.json").read_text())
    assert meta["config"]["agents"][3]["params"]["theta_p"] == 0.3


def _bad_files(tmp_path: Path, sig: Path) -> list[tuple[Path, str]]:
    cases = []
    notjson = write_vt(tmp_path / "notjson", sig)
    notjson.write_text("{ not json")
    cases.append((notjson, "not JSON"))
    missing = write_vt(tmp_path / "missing", sig)
    doc = json.loads(missing.read_text())
    del doc["theta_s"]
    missing.write_text(json.dumps(doc))
    cases.append((missing, "no theta_s estimate"))
    nonfinite = write_vt(tmp_path / "nan", sig)
    nonfinite.write_text(nonfinite.read_text().replace('"estimate": 0.75', '"estimate": NaN'))
    cases.append((nonfinite, "omega must be a finite number"))
    cases.append((write_vt(tmp_path / "neg", sig, theta_v=-0.1), "theta_v must be a finite"))
    nosig = write_vt(tmp_path / "nosig", sig)
    (nosig.parent / "signature.npz").unlink()
    cases.append((nosig, "signature file 'signature.npz' is missing"))
    cases.append((tmp_path / "empty-dir", "fitted VT file not found"))
    (tmp_path / "empty-dir").mkdir()
    return cases


def test_bad_vt_files_are_one_line_exit_2_nothing_written(tmp_path, sig, cli):
    from cyberplayer.game.fitted_vt import load_vt

    for path, words in _bad_files(tmp_path, sig):
        with pytest.raises(CyberplayerError, match=words):
            load_vt(path)
        out = tmp_path / f"out-{path.parent.name}"
        for argv in (
            ["simulate", "--members", "5,4", "--vt", f"#2={path}", "--trials", "1"],
            ["train", "--target", str(path), "--blocks", "1"],
        ):
            r = cli(*argv, "--out", out)
            assert r.returncode == 2, (argv, r.stderr)
            assert r.stderr.count("\n") == 1 and words in r.stderr, r.stderr
            assert not out.exists()
    good = write_vt(tmp_path / "good", sig)
    before = good.read_bytes()
    for argv in (  # the fitted VT's folder is an input: never an --out, even with --force
        ["train", "--target", str(good), "--out", str(good.parent), "--force"],
        ["simulate", "--members", "5,4", "--vt", f"#2={good}", "--out", str(good.parent)],
    ):
        r = cli(*argv, "--force")
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and "input" in r.stderr, r.stderr
    assert good.read_bytes() == before and (good.parent / "signature.npz").is_file()
    for spec, words in [
        (f"{good}", "give VTk=FILE"),
        (f"VT3={good}", "VT3 is not in the group"),
        (f"#5={good}", "member '#5' is not in the group"),
    ]:
        r = cli("simulate", "--members", "5,6,7,4", "--vt", spec, "--out", tmp_path / "o")
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and words in r.stderr, r.stderr
        assert not (tmp_path / "o").exists()


def test_serve_and_protocol_take_a_fitted_vt(tmp_path, sig):
    from cyberplayer.app.live.game import LiveConfig, make_seats

    vt = write_vt(tmp_path / "fit", sig, omega=0.5)
    seats = make_seats(LiveConfig(humans=1, cp=0, vt=2, vt_seats=(str(vt), "VT6")))
    assert [s.name for s in seats] == ["H0", "VT-P7", "VT6"]
    assert seats[1].vt.params.omega == 0.5 and seats[1].vt.signature.name == "person"
    bad = write_vt(tmp_path / "bad", sig, theta_s=-1)
    with pytest.raises(CyberplayerError, match="theta_s must be a finite number >= 0"):
        LiveConfig(humans=1, cp=0, vt=1, vt_seats=(str(bad),)).validate()
    from cyberplayer.app.live.protocol import load_protocol

    proto = tmp_path / "p.toml"
    proto.write_text(
        'name = "p"\nseed = 1\n[[rooms]]\nname = "a"\n[[seats]]\nkind = "human"\n'
        '[[seats]]\nkind = "vt"\nfitted = "fit/vt.json"\n'
        '[[blocks]]\nconditions = [{topology = "complete", duration = 10.0}]\n'
    )
    assert load_protocol(proto).vt_seats == (str(vt),)


def test_train_target_vt_json_records_the_fitted_vt_in_the_model(tmp_path, sig, monkeypatch, cli):
    """``train --target vt.json`` at toy sizes: the CP takes VT4's seat, its training and
    assessment group's target is the fitted VT (parameters and signature), and the model's
    metadata records its parameters."""
    from cyberplayer.learn.dqn import training_members
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.pipelines import calibration as cal_mod
    from cyberplayer.pipelines.target import (
        parse_target,
        target_config,
        target_members,
        train_target,
    )

    vt = write_vt(tmp_path / "fit", sig, omega=0.55, theta_s=0.18)
    target = parse_target(str(tmp_path / "fit"))
    assert target.vt == 4 and target.name == "VT-P7" and target.fitted == str(vt)
    members = target_members(target, None)
    assert members == "5,6,7,4"
    cfg = target_config("closed_loop", target, members)
    vts = training_members(cfg)
    assert vts[-1].params.omega == 0.55 and vts[-1].params.theta_s == 0.18
    assert vts[-1].signature.name == "person" and vts[0].name == "VT5"
    monkeypatch.setattr(cal_mod, "MAX_CANDIDATES", 2)  # test_target's toy sizes
    out = tmp_path / "run"
    train_target(
        str(vt),
        out,
        mode="closed_loop",
        blocks=1,
        calibration_blocks=1,
        overrides={"max_trials": 8, "min_trials": 8},
        workers=1,
        progress=False,
        trials=10,
        duration_s=10.0,
    )
    meta = load_policy(out / "model.pt").metadata
    assert meta["target"]["name"] == "VT-P7" and meta["target"]["fitted_vt"] == str(vt)
    assert meta["config"]["target_vt"] == str(vt)
    params = meta["target_vt"]["params"]
    assert params["omega"] == 0.55 and params["theta_s"] == 0.18 and params["theta_p"] == 0.8
    assert meta["target_vt"]["signature_sha256"] == meta["target_signature_sha256"]
    assert "VT-P7" in (out / "report.md").read_text()
    # validate --model plays it in its own group against the fitted VT it was trained for
    r = cli(
        *["validate", "--model", out / "model.pt", "--trials", 2, "--duration", 10],
        *["--out", tmp_path / "v", "--no-progress"],
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "v" / "summary.json").read_text())
    assert summary["config"]["target"] == "VT-P7" and summary["config"]["mode"] == "closed_loop"
    assert "VT-P7" in r.stdout


def test_serve_vt_seat_option(tmp_path, sig):
    import argparse

    from cyberplayer.app.live.cli import add_serve_parser, config_from_args

    vt = write_vt(tmp_path / "fit", sig)
    parser = argparse.ArgumentParser()
    add_serve_parser(parser.add_subparsers(dest="command"), argparse.ArgumentParser)
    args = parser.parse_args(["serve", "--vt-seat", str(tmp_path / "fit"), "--vt-seat", "VT5"])
    cfg = config_from_args(args)
    assert cfg.vt == 2 and cfg.vt_seats == (str(tmp_path / "fit"), "VT5")
    bad = write_vt(tmp_path / "bad", sig)
    bad.write_text("[]")
    with pytest.raises(CyberplayerError, match="not a JSON object"):
        config_from_args(parser.parse_args(["serve", "--vt-seat", str(bad)]))
    assert vt.is_file()


def test_validate_and_assess_take_a_fitted_vt_as_target(tmp_path, sig, cli):
    vt = write_vt(tmp_path / "fit", sig, theta_s=0.2)
    small = ["--trials", 2, "--duration", 10, "--no-progress"]
    r = cli("validate", "--vt", f"VT4={vt}", *small, "--out", tmp_path / "v")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "v" / "summary.json").read_text())
    assert summary["config"]["target"] == "VT-P7"
    # the fitted VT's own parameters are recorded, not only its name (target last)
    target = summary["players"][-1]
    assert target["name"] == "VT-P7" and target["params"]["theta_s"] == 0.2
    assert target["signature"] == "person"
    assert summary["players"][0]["params"] == paper_vt(5).params.as_dict()
    r = cli(
        *["assess", "--vt", f"#4={vt}", "--blocks", 1, "--modes", "closed_loop", *small],
        *["--workers", 1, "--out", tmp_path / "a"],
    )
    assert r.returncode == 0, r.stderr
    assert "VT-P7" in r.stdout
    players = json.loads((tmp_path / "a" / "summary.json").read_text())["players"]
    assert players[-1]["name"] == "VT-P7" and players[-1]["params"]["theta_s"] == 0.2
