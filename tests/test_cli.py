"""The command line end to end, on real files, with every bad-input case.

The commands run in-process (the ``cli`` fixture of conftest.py: ``cyberplayer.app.cli.main``);
the installed console script itself runs in a subprocess in ``test_simulate_end_to_end``
and ``test_help_lists_commands`` (``entry_point``).
"""

import json

import numpy as np
import pytest

from cyberplayer.io.files import read_trajectories


def test_simulate_end_to_end(cli, entry_point, tmp_path):
    out = tmp_path / "run"
    r = cli(
        "simulate",
        "--group",
        "validation",
        "--topology",
        "random",
        "--duration",
        "6",
        "--trials",
        "2",
        "--seed",
        "3",
        "--out",
        out,
    )
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "columns.json",
        "meta.json",
        "trajectories.csv",
        "trial.png",
    ]
    assert (out / "trial.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((out / "meta.json").read_text())
    assert meta["config"]["seed"] == 3 and meta["config"]["n_trials"] == 2
    assert meta["provenance"]["cyberplayer"]
    assert [a["name"] for a in meta["config"]["agents"]] == ["VT5", "VT6", "VT7", "VT4"]
    graphs = np.array(meta["graphs"])
    assert graphs.shape == (2, 4, 4)
    header = (out / "trajectories.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["trial", "t", "agent"] and {"x", "v"} <= set(header)
    tr = read_trajectories(out / "trajectories.csv")
    assert tr["x"].shape == (2, 4, 210)
    np.testing.assert_array_equal(tr["x"][:, :, 0], 0.0)
    # Same seed, same file, also from the installed command in a fresh interpreter.
    out2 = tmp_path / "run2"
    r = entry_point("simulate", "--duration", "6", "--trials", "2", "--seed", "3", "--out", out2)
    assert r.returncode == 0, r.stderr
    assert (out / "trajectories.csv").read_bytes() == (out2 / "trajectories.csv").read_bytes()


def test_custom_adjacency_and_fixed_topologies(cli, tmp_path):
    adj = tmp_path / "ring.csv"
    adj.write_text("0,1,0,1\n1,0,1,0\n0,1,0,1\n1,0,1,0\n")
    out = tmp_path / "custom"
    r = cli("simulate", "--topology", "custom", "--adjacency", adj, "--duration", "3", "--out", out)
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "meta.json").read_text())
    np.testing.assert_array_equal(meta["graphs"][0], np.loadtxt(adj, delimiter=","))
    for topo in ("star", "path", "ring", "complete"):
        assert (
            cli(
                "simulate", "--topology", topo, "--duration", "2", "--out", tmp_path / topo
            ).returncode
            == 0
        )


def _expect_error(cli, tmp_path, *args, match):
    out = tmp_path / "out"
    r = cli("simulate", *args, "--out", out)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), r.stderr
    assert "Traceback" not in r.stderr
    assert match in lines[0], lines[0]
    assert not out.exists(), "nothing may be written on bad input"
    assert not list(tmp_path.glob(".out.*")), "no partial folder may be left behind"


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("--group", "nonsense"), "unknown group preset"),
        (("--topology", "lattice"), "invalid choice: 'lattice'"),
        (("--duration", "-5"), "positive"),
        (("--duration", "abc"), "not a number"),
        (("--trials", "0"), "at least 1"),
        (("--members", "5,9"), "unknown virtual trainer"),
        (("--role", "boss"), "invalid choice: 'boss'"),
        (("--topology", "custom"), "--adjacency"),
    ],
)
def test_bad_options(cli, tmp_path, args, match):
    _expect_error(cli, tmp_path, *args, match=match)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("0,1,1\n1,0,1\n", "square"),
        ("0,1,0,0\n0,0,1,0\n0,1,0,1\n0,0,1,0\n", "symmetric"),
        ("1,1,0,0\n1,0,1,0\n0,1,0,1\n0,0,1,0\n", "self loop"),
        ("0,1,0,0\n1,0,0,0\n0,0,0,0\n0,0,0,0\n", "isolated"),
        ("0,1,x,0\n1,0,1,0\n0,1,0,1\n0,0,1,0\n", "adj.csv"),
    ],
)
def test_malformed_adjacency(cli, tmp_path, text, match):
    adj = tmp_path / "adj.csv"
    adj.write_text(text)
    _expect_error(cli, tmp_path, "--topology", "custom", "--adjacency", adj, match=match)


def test_missing_adjacency_file(cli, tmp_path):
    missing = tmp_path / "none.csv"
    _expect_error(cli, tmp_path, "--topology", "custom", "--adjacency", missing, match="none.csv")


def test_adjacency_of_wrong_size(cli, tmp_path):
    adj = tmp_path / "adj.csv"
    adj.write_text("0,1,1\n1,0,1\n1,1,0\n")
    _expect_error(cli, tmp_path, "--topology", "custom", "--adjacency", adj, match="3 nodes")


def test_missing_and_malformed_matlab_signatures(cli, tmp_path):
    _expect_error(cli, tmp_path, "--matlab-signatures", tmp_path / "nowhere", match="not found")
    bad = tmp_path / "models"
    bad.mkdir()
    for k in range(1, 8):
        (bad / f"trained_MM_player{k}.mat").write_bytes(b"not a mat file")
    (bad / "codebook256.mat").write_bytes(b"nor this")
    _expect_error(cli, tmp_path, "--matlab-signatures", bad, match=".mat")


def test_existing_output_is_not_overwritten(cli, tmp_path):
    out = tmp_path / "keep"
    out.mkdir()
    (out / "precious.txt").write_text("data")
    r = cli("simulate", "--duration", "2", "--out", out)
    assert r.returncode == 2 and "already exists" in r.stderr
    assert (out / "precious.txt").read_text() == "data"
    r = cli("simulate", "--duration", "2", "--out", out, "--force")
    assert (
        r.returncode == 0 and (out / "meta.json").is_file() and not (out / "precious.txt").exists()
    )


def test_help_lists_commands(cli, entry_point):
    r = entry_point("--help")  # the installed command itself
    assert r.returncode == 0 and "simulate" in r.stdout
    r = cli("simulate", "--help")
    assert r.returncode == 0 and "--topology" in r.stdout and "--seed" in r.stdout
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("cyberplayer ")


def test_signature_from_csv_recording(cli, tmp_path):
    t = np.arange(0, 20, 0.03)
    csv = tmp_path / "person.csv"
    csv.write_text(
        "t,x\n" + "\n".join(f"{a:.2f},{0.3 * np.sin(2 * np.pi * 0.4 * a):.6f}" for a in t)
    )
    out = tmp_path / "rec"
    r = cli("simulate", "--duration", "5", "--signature", f"VT4={csv}", "--out", out)
    assert r.returncode == 0, r.stderr
    tr = read_trajectories(out / "trajectories.csv")
    # VT4 (last) follows the recording's 0.4 Hz sinusoid as its signature velocity.
    sv = tr["sigma_v"][0, 3]
    assert np.abs(sv).max() == pytest.approx(0.3 * 2 * np.pi * 0.4, rel=0.05)


@pytest.mark.parametrize(
    ("content", "name", "match"),
    [
        ("t,x\n0,0.1\n0.03,nan\n0.06,0.2\n0.09,0.1\n0.12,0.0\n", "nan.csv", "nan.csv"),
        ("t,x\n0.06,0.1\n0.03,0.1\n0.0,0.2\n0.09,0.1\n0.12,0.0\n", "order.csv", "order.csv"),
        ("time,pos\n0,0.1\n", "cols.csv", "cols.csv"),
        ("not a mat file", "broken.mat", "broken.mat"),
    ],
)
def test_malformed_signature_files(cli, tmp_path, content, name, match):
    f = tmp_path / name
    f.write_text(content)
    _expect_error(cli, tmp_path, "--signature", f"VT4={f}", match=match)


def test_signature_for_unknown_or_absent_vt(cli, tmp_path):
    _expect_error(cli, tmp_path, "--signature", f"VT9={tmp_path / 'x.csv'}", match="VT9")
    _expect_error(cli, tmp_path, "--signature", str(tmp_path / "missing.csv"), match="missing.csv")


def test_signature_fit_then_simulate_with_the_model(cli, tmp_path):
    rng = np.random.default_rng(0)
    t = np.arange(0, 40, 0.03)
    x = 0.3 * np.sin(2 * np.pi * 0.5 * t + 0.5 * np.sin(2 * np.pi * 0.05 * t)) + 0.01 * rng.normal(
        size=t.size
    )
    csv = tmp_path / "person.csv"
    csv.write_text("t,x\n" + "\n".join(f"{a:.2f},{b:.6f}" for a, b in zip(t, x, strict=True)))
    model = tmp_path / "person.npz"
    r = cli("signature", "fit", csv, "--out", model, "--seed", "0")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "sim"
    r = cli("simulate", "--duration", "10", "--signature", f"VT4={model}", "--out", out)
    assert r.returncode == 0, r.stderr
    sv = read_trajectories(out / "trajectories.csv")["sigma_v"][0, 3]
    # The fitted model reproduces the person's velocity scale (0.3 * 2 pi * 0.5 ~ 0.94 peak).
    assert 0.3 < np.std(sv) < 1.0
    bad = tmp_path / "short.csv"
    bad.write_text("t,x\n0,0.1\n0.03,0.2\n")
    r = cli("signature", "fit", bad, "--out", tmp_path / "m2.npz")
    assert (
        r.returncode == 2 and r.stderr.startswith("error:") and not (tmp_path / "m2.npz").exists()
    )
