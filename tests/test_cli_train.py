"""cyberplayer train and reproduce end to end, on real files."""

import json
import subprocess
import sys

import numpy as np
import pytest

import cyberplayer

QUICK = ["--set", "trial_s=3", "--set", "learning_starts=64", "--set", "buffer_size=5000",
         "--set", "checkpoint_every=2", "--no-progress"]  # fmt: skip


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "cyberplayer", *map(str, args)],
                          capture_output=True, text=True, timeout=600)  # fmt: skip


def test_train_writes_everything_and_resume_is_exact(tmp_path):
    full = tmp_path / "full"
    r = run_cli("train", "--out", full, "--max-trials", "4", *QUICK)
    assert r.returncode == 0, r.stderr
    for f in ("model.pt", "training.csv", "training_curve.png", "meta.json", "checkpoint.npz"):
        assert (full / f).is_file(), f
    meta = json.loads((full / "meta.json").read_text())
    assert meta["trials"] == 4 and meta["config"]["preset"] == "default" and meta["seed"] == 0
    rows = (full / "training.csv").read_text().splitlines()
    assert len(rows) == 5 and rows[0].startswith("trial,epsilon")
    # Interrupted after 2 trials, then resumed to 4: the same model.
    part = tmp_path / "part"
    assert run_cli("train", "--out", part, "--max-trials", "2", *QUICK).returncode == 0
    r = run_cli("train", "--out", part, "--max-trials", "4", "--resume", *QUICK)
    assert r.returncode == 0, r.stderr
    obs = np.random.default_rng(0).normal(0, 0.3, (20, 13))  # 4N + the signature input
    a = cyberplayer.load_policy(full / "model.pt").q_values(obs)
    b = cyberplayer.load_policy(part / "model.pt").q_values(obs)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("--preset", "turbo"), "unknown training preset"),
        (("--set", "nonsense=1"), "expected KEY=VALUE"),
        (("--set", "max_neighbours=0"), "max_neighbours must be at least 1"),
        (("--set", "lr=fast"), "not a valid lr"),
        (("--resume",), "nothing to resume"),
    ],
)
def test_train_bad_input(tmp_path, args, match):
    out = tmp_path / "t"
    r = run_cli("train", "--out", out, *args, *QUICK)
    assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_resume_with_another_preset_or_existing_output_is_refused(tmp_path):
    out = tmp_path / "t"
    assert run_cli("train", "--out", out, "--max-trials", "2", *QUICK).returncode == 0
    before = (out / "model.pt").read_bytes()
    r = run_cli("train", "--out", out, "--preset", "paper", "--resume", "--max-trials", "3", *QUICK)
    assert r.returncode == 2 and "another configuration" in r.stderr
    r = run_cli("train", "--out", out, "--max-trials", "3", *QUICK)
    assert r.returncode == 2 and "already exists" in r.stderr
    assert (out / "model.pt").read_bytes() == before  # nothing overwritten


def test_divergence_is_reported_and_checkpoint_kept(tmp_path):
    out = tmp_path / "d"
    r = run_cli("train", "--out", out, "--max-trials", "6", *QUICK, "--set", "optimizer=sgd",
                "--set", "lr=10000", "--set", "loss=mse", "--set", "checkpoint_every=1",
                "--set", "learning_starts=200")  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "diverged at trial" in r.stderr and "checkpoint kept" in r.stderr
    assert (out / "checkpoint.npz").is_file() and not (out / "model.pt").exists()


def test_reproduce_trains_validates_and_reports(tmp_path):
    out = tmp_path / "paper"
    r = run_cli("reproduce", "--quick", "--out", out, *QUICK)
    assert r.returncode == 0, r.stderr
    assert ".partial" not in r.stdout and str(out) in r.stdout
    for f in ("report.md", "train/model.pt", "train/training_curve.png", "validate/summary.json",
              "validate/boxplots.png", "validate/metrics.csv"):  # fmt: skip
        assert (out / f).is_file(), f
    summary = json.loads((out / "validate" / "summary.json").read_text())
    assert summary["config"]["n_trials"] == 20 and summary["policy"]["source"].endswith("model.pt")
    assert "## Validation" in (out / "report.md").read_text()
