"""Progress bars (validate, the lead calibration) and TensorBoard logs of training."""

from __future__ import annotations

import csv
import struct
from pathlib import Path

import numpy as np

import cyberplayer
from cyberplayer.app.main import main
from cyberplayer.evaluation.validation import ValidationConfig, validate
from cyberplayer.game.presets import group
from cyberplayer.learn.anticipation import calibrate_lead

QUICK = [
    "--set",
    "trial_s=3",
    "--set",
    "learning_starts=64",
    "--set",
    "buffer_size=5000",
    "--set",
    "checkpoint_every=2",
    "--set",
    "anticipation=fixed",
    "--no-progress",
]


def _scalars(folder: Path) -> dict[str, dict[int, float]]:
    """Every scalar of the TensorBoard event files in ``folder`` (TFRecord framing)."""
    from tensorboardX.proto import event_pb2

    out: dict[str, dict[int, float]] = {}
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        pos = 0
        while pos < len(data):
            (n,) = struct.unpack_from("<Q", data, pos)
            event = event_pb2.Event.FromString(data[pos + 12 : pos + 12 + n])
            pos += 12 + n + 4
            for v in event.summary.value:
                out.setdefault(v.tag, {})[event.step] = v.simple_value
    return out


def test_tensorboard_scalars_equal_training_csv_and_resume_continues(tmp_path, capsys):
    out, board = tmp_path / "run", tmp_path / "tb"
    assert (
        main(["train", "--out", str(out), "--max-trials", "2", "--tensorboard", str(board), *QUICK])
        == 0
    )
    assert (
        main(
            [
                "train",
                "--out",
                str(out),
                "--max-trials",
                "4",
                "--resume",
                "--tensorboard",
                str(board),
                *QUICK,
            ]
        )
        == 0
    )
    capsys.readouterr()
    rows = list(csv.DictReader((out / "training.csv").open()))
    scalars = _scalars(board)
    assert len(rows) == 4
    trials = [int(r["trial"]) for r in rows]
    assert trials == [0, 1, 2, 3]
    for name in ("epsilon", "mean_reward", "rms_gap", "moving_gap", "steps"):
        got = scalars[f"train/{name}"]
        assert sorted(got) == trials, name  # the step is training.csv's trial
        want = [float(r[name]) for r in rows]
        # the CSV keeps 6 digits
        np.testing.assert_allclose([got[k] for k in trials], want, rtol=1e-5)


def test_tensorboard_refuses_a_file(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    code = main(
        [
            "train",
            "--out",
            str(tmp_path / "r"),
            "--max-trials",
            "2",
            "--tensorboard",
            str(tmp_path / "f"),
            *QUICK,
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "is a file, not a folder" in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_validate_progress_bar_counts_every_step(capsys):
    cp = cyberplayer.load_policy(cyberplayer.pretrained_policy_path())
    cfg = ValidationConfig(n_trials=2, duration_s=10.5, seed=3)
    quiet = validate(cp, cfg)
    assert capsys.readouterr().err == ""
    shown = validate(cp, cfg, progress=True)
    err = capsys.readouterr().err
    assert "validating" in err and "359/359" in err  # 10.5 s: 360 samples, 359 steps
    np.testing.assert_array_equal(quiet.cp_x, shown.cp_x)


def test_lead_calibration_in_batches_is_the_same_and_shows_progress(capsys):
    members = group("training")
    one = calibrate_lead(members, n_trials=30, duration_s=20.0)  # batches of 25 and 5
    assert capsys.readouterr().err == ""
    from cyberplayer.learn import anticipation

    saved = anticipation._BATCH
    try:
        anticipation._BATCH = 30  # one batch
        whole = calibrate_lead(members, n_trials=30, duration_s=20.0, progress=True)
    finally:
        anticipation._BATCH = saved
    assert one == whole
    assert "calibrating the lead" in capsys.readouterr().err


def test_a_finished_run_resumes_to_a_larger_cap_as_if_run_at_once(tmp_path, capsys):
    # Fewer trials than checkpoint_every (100): the run still ends with a checkpoint, as
    # its meta.json says, and the resumed run equals one run to the larger cap.
    quick = [a for a in QUICK if a != "checkpoint_every=2"]
    quick = [a for i, a in enumerate(quick) if not (a == "--set" and quick[i + 1] == "--set")]
    short, long = tmp_path / "short", tmp_path / "long"
    assert main(["train", "--out", str(short), "--max-trials", "3", "--seed", "4", *quick]) == 0
    assert (short / "checkpoint.npz").is_file()
    argv = ["train", "--out", str(short), "--max-trials", "5", "--resume", *quick]
    assert main(argv) == 0
    assert main(["train", "--out", str(long), "--max-trials", "5", "--seed", "4", *quick]) == 0
    capsys.readouterr()
    a = list(csv.DictReader((short / "training.csv").open()))
    b = list(csv.DictReader((long / "training.csv").open()))
    assert len(a) == 5
    keep = ("trial", "epsilon", "mean_reward", "rms_gap", "steps")
    assert [{k: r[k] for k in keep} for r in a] == [{k: r[k] for k in keep} for r in b]
    wa = cyberplayer.load_policy(short / "model.pt").weights
    wb = cyberplayer.load_policy(long / "model.pt").weights
    assert all(np.array_equal(x, y) for x, y in zip(wa, wb, strict=True))
