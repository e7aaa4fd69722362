"""cyberplayer train and reproduce end to end, on real files."""

import json
import re
import shutil

import numpy as np
import pytest

import cyberplayer
from cyberplayer.pipelines import workflows

QUICK = [
    "--set",
    "trial_s=3",
    "--set",
    "learning_starts=64",
    "--set",
    "buffer_size=5000",
    "--set",
    "checkpoint_every=2",
    "--no-progress",
]
# The default preset's leads without the 8 s calibration (its tests: test_anticipation.py
# and the emulate tests below).
FIXED = [*QUICK, "--set", "anticipation=fixed"]


def test_train_writes_everything_and_resume_is_exact(cli, tmp_path):
    full = tmp_path / "full"
    r = cli("train", "--out", full, "--max-trials", "4", *FIXED)
    assert r.returncode == 0, r.stderr
    for f in ("model.pt", "training.csv", "training_curve.png", "meta.json", "checkpoint.npz"):
        assert (full / f).is_file(), f
    meta = json.loads((full / "meta.json").read_text())
    assert meta["trials"] == 4 and meta["config"]["preset"] == "closed_loop" and meta["seed"] == 0
    # No preset: the default method, imitation of VT4's law (recorded in the metadata).
    assert meta["algorithm"] == meta["config"]["algorithm"] == "imitation"
    rows = (full / "training.csv").read_text().splitlines()
    assert len(rows) == 5 and rows[0].startswith("trial,epsilon")
    # Interrupted after 2 trials, then resumed to 4: the same model.
    part = tmp_path / "part"
    assert cli("train", "--out", part, "--max-trials", "2", *FIXED).returncode == 0
    r = cli("train", "--out", part, "--max-trials", "4", "--resume", *FIXED)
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
        (("--set", "max_neighbours=0"), "max_neighbours must be a whole number in [1, 256]"),
        (("--set", "lr=fast"), "not a valid lr"),
        (("--resume",), "nothing to resume"),
    ],
)
def test_train_bad_input(cli, tmp_path, args, match):
    out = tmp_path / "t"
    r = cli("train", "--out", out, *args, *QUICK)
    assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_resume_with_another_preset_or_existing_output_is_refused(cli, tmp_path):
    out = tmp_path / "t"
    assert cli("train", "--out", out, "--max-trials", "2", *FIXED).returncode == 0
    before = (out / "model.pt").read_bytes()
    r = cli("train", "--out", out, "--preset", "paper", "--resume", "--max-trials", "3", *QUICK)
    assert r.returncode == 2 and "another configuration" in r.stderr
    r = cli("train", "--out", out, "--max-trials", "3", *QUICK)
    assert r.returncode == 2 and "already exists" in r.stderr
    assert (out / "model.pt").read_bytes() == before  # nothing overwritten


def test_divergence_is_reported_and_checkpoint_kept(cli, tmp_path):
    out = tmp_path / "d"
    r = cli(
        "train",
        "--out",
        out,
        "--max-trials",
        "6",
        *FIXED,
        "--set",
        "optimizer=sgd",
        "--set",
        "lr=10000",
        "--set",
        "loss=mse",
        "--set",
        "checkpoint_every=1",
        "--set",
        "learning_starts=200",
    )
    assert r.returncode == 2, r.stderr
    assert "diverged at trial" in r.stderr and "checkpoint kept" in r.stderr
    assert (out / "checkpoint.npz").is_file() and not (out / "model.pt").exists()


def test_reproduce_trains_validates_and_reports(cli, tmp_path, monkeypatch):
    # --quick caps the training at workflows.QUICK_TRIALS (400): a handful checks the
    # pipeline, and one assessment block of 4 trials.
    monkeypatch.setattr(workflows, "QUICK_TRIALS", 4)
    monkeypatch.setattr(workflows, "QUICK_ASSESS_BLOCKS", 1)
    monkeypatch.setattr(workflows, "ASSESS_TRIALS", 4)
    out = tmp_path / "paper"
    r = cli("reproduce", "--quick", "--out", out, *FIXED)
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "train" / "meta.json").read_text())["trials"] == 4
    assert ".partial" not in r.stdout and str(out) in r.stdout
    for f in (
        "report.md",
        "train/model.pt",
        "train/training_curve.png",
        "validate/summary.json",
        "validate/boxplots.png",
        "validate/metrics.csv",
        "assess/summary.json",
        "assess_shipped/summary.json",
    ):
        assert (out / f).is_file(), f
    summary = json.loads((out / "validate" / "summary.json").read_text())
    assert summary["config"]["n_trials"] == 20 and summary["policy"]["source"].endswith("model.pt")
    report = (out / "report.md").read_text()
    # It opens with what was done and the verdicts in words, the configuration last.
    heads = [line for line in report.splitlines() if line.startswith("## ")]
    assert heads == [
        "## What was done",
        "## Verdict",
        "## Equivalence (a short assessment)",
        "## Figures",
        "## Appendix: configuration",
    ]
    # The default method, in closed loop, beside the shipped closed-loop CP; the short
    # assessment says what it cannot show.
    assert "imitation of the target VT's control law" in report
    assert summary["config"]["mode"] == "closed_loop"
    assert "What 1 block can show" in report and "cannot show: that a CP is equivalent" in report
    assert "passes" in report.split("## Figures")[0] and "expected of a quick run" in report
    assert report.index("```json") > report.index("## Appendix")
    # Every embedded figure exists; the shipped CP was validated on the same trials.
    for image in re.findall(r"!\[[^]]*\]\(([^)]+)\)", report):
        assert (out / image).is_file(), image
    shipped = json.loads((out / "validate_shipped" / "summary.json").read_text())
    assert shipped["config"] == summary["config"]
    assert shipped["policy"]["source"].endswith("pretrained_cp_closed_loop.pt")
    assert shipped["policy"]["algorithm"] == "imitation"  # an older file, described right
    assessed = json.loads((out / "assess" / "summary.json").read_text())
    assert assessed["modes"].keys() == {"closed_loop"}


def _person_csv(path, seconds=120.0, seed=3):
    """A synthetic person: a 0.35 Hz oscillation with slow amplitude and phase wander."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 0.03)
    wander = np.cumsum(rng.normal(0, 0.02, t.size))
    x = 0.3 * (1 + 0.2 * np.sin(0.1 * t)) * np.sin(2 * np.pi * 0.35 * t + wander)
    path.write_text("t,x\n" + "".join(f"{a:.4f},{b:.6f}\n" for a, b in zip(t, x, strict=True)))
    return path


def test_emulate_fits_trains_validates_and_resumes(cli, tmp_path):
    rec = _person_csv(tmp_path / "person.csv")
    out = tmp_path / "em"
    tiny = [
        "--set",
        "max_trials=3",
        "--set",
        "min_trials=1",
        "--blocks",
        "1",
        "--gain-blocks",
        "1",
        *QUICK,
    ]
    r = cli("emulate", rec, "--out", out, *tiny)
    assert r.returncode == 0, r.stderr
    assert "validation criteria" in r.stdout and "anticipation lead" in r.stderr
    assert "the emulation criteria hold (shadow " in r.stdout
    for f in (
        "signature.npz",
        "train/model.pt",
        "train/meta.json",
        "validate/summary.json",
        "validate/boxplots.png",
        "closed_loop/model.pt",
        "assess/summary.json",
        "assess/blocks.csv",
        "velocity.png",
        "velocity.json",
        "report.md",
        "meta.json",
    ):
        assert (out / f).is_file(), f
    # Both CPs assessed against the person's VT on blocks apart from every other trial;
    # the report says per mode and criterion whether the emulation holds.
    assessed = json.loads((out / "assess" / "summary.json").read_text())
    assert assessed["config"]["seed"] == 1_000_000 and assessed["config"]["blocks"] == 1
    assert set(assessed["modes"]) == {"shadow", "closed_loop"}
    assert assessed["policy"]["closed_loop"]["source"].endswith("closed_loop/model.pt")
    cl_meta = json.loads((out / "closed_loop" / "meta.json").read_text())
    assert cl_meta["config"]["imitation_hold"] == "matched"
    assert cl_meta["config"]["action_range"] == "target"
    assert cl_meta["action_calibration"]["scale"] == cl_meta["actions"][-1] / 4 >= 1
    meta = json.loads((out / "meta.json").read_text())
    # The closed-loop CP's signature gain: the preset's, then one step the way its
    # calibration blocks (apart from the assessment's) ask; the CP kept is the one scored
    # lowest, copied whole.
    gain = json.loads((out / "gain" / "calibration.json").read_text())
    tried = [c["gain"] for c in gain["candidates"]]
    assert tried[0] == 1.02 and 2 <= len(tried) <= 3 and gain["seed"] == 2_000_000
    assert gain["blocks"] == 1 and gain["trials"] == 60
    assert tried[1] == round(1.02 + (-0.03 if gain["candidates"][0]["imbalance"] > 0 else 0.03), 3)
    best = min(gain["candidates"], key=lambda c: c["score"])
    assert gain["chosen"] == best["gain"] == cl_meta["config"]["imitation_signature_gain"]
    chosen_dir = out / "gain" / f"gain-{best['gain']:.3f}"
    assert (out / "closed_loop" / "model.pt").read_bytes() == (chosen_dir / "model.pt").read_bytes()
    assert meta["closed_loop_gain"] == gain
    train_meta = json.loads((out / "train" / "meta.json").read_text())
    summary = json.loads((out / "validate" / "summary.json").read_text())
    # The CP was trained against, and validated against, the fitted person.
    assert train_meta["config"]["target_signature"] == str(out.resolve() / "signature.npz")
    assert train_meta["config"]["anticipation"] == "calibrated" and train_meta["trials"] == 3
    assert meta["target_lead"] == train_meta["target_lead"] == meta["lead_calibration"]["lead"]
    assert summary["config"]["n_trials"] == 60
    assert meta["passes"] == summary["all_accepted"] and meta["provenance"]["cyberplayer"]
    report = (out / "report.md").read_text()
    assert ("**passes**" in report) == meta["passes"] and "| p>0.05:rms |" in report
    for mode in ("shadow", "closed_loop"):
        ok = all(meta["emulation"][mode].values())
        assert meta["holds"][mode] == ok
        gate = assessed["modes"][mode]["gate_pass_fraction"] >= 0.6
        assert meta["emulation"][mode]["gate>=60%"] == gate
    assert "| equivalent:max_xcov |" in report and "## Emulation criteria per mode" in report
    assert f"signature gain **{gain['chosen']:.3f}**" in report
    emd = json.loads((out / "velocity.json").read_text())["emd_to_vt"]
    assert set(emd) == {"person (recording)", "CP, shadow mode", "CP, closed loop"}
    assert meta["velocity_emd_to_vt"] == emd and all(v >= 0 for v in emd.values())
    # The validated CP is the snapshot that did best on calibration trials of other seeds.
    rows = (out / "selection.csv").read_text().splitlines()
    assert rows[0].startswith("trial,n_pass,n_checks,min_p,p_phase_error") and len(rows) == 4
    table = [dict(zip(rows[0].split(","), r.split(","), strict=True)) for r in rows[1:]]
    assert [r["trial"] for r in table] == ["1", "2", "3"]
    best = [r for r in table if r["selected"] == "1"]
    assert len(best) == 1
    ranked = max(table, key=lambda r: (int(r["n_pass"]), float(r["min_p"]), int(r["trial"])))
    assert best[0] is ranked
    trial = int(best[0]["trial"])
    src = out / "train" / ("model.pt" if trial == 3 else f"snapshots/trial_{trial:05d}.pt")
    assert (out / "model.pt").read_bytes() == src.read_bytes()
    sel = json.loads((out / "selection.json").read_text())
    assert (
        sel["trial"] == trial
        and sel["calibration_seed"] == 100_000 == meta["selection"]["calibration_seed"]
    )
    assert summary["policy"]["source"] == str(out.resolve() / "model.pt")
    assert f"trial {trial} of 3" in report
    # Everything done: --resume redoes nothing and keeps the model.
    before = (out / "train" / "model.pt").read_bytes()
    r = cli("emulate", rec, "--out", out, "--resume", *tiny)
    assert r.returncode == 0, r.stderr
    assert "trained" not in r.stdout and (out / "train" / "model.pt").read_bytes() == before
    assert "anticipation lead" not in r.stderr and "selected:" not in r.stderr
    assert "signature gain" not in r.stderr
    # An existing folder without --resume/--force, a target of its own: refused.
    r = cli("emulate", rec, "--out", out, *tiny)
    assert r.returncode == 2 and "already exists" in r.stderr
    r = cli("emulate", rec, "--out", tmp_path / "x", "--set", f"target_signature={rec}")
    assert r.returncode == 2 and "emulate fits the signature itself" in r.stderr
    # --select last: the final model, no calibration runs. Its fit and training would be those
    # above (same recording, seed and settings): copied, and --resume goes on from there.
    last = tmp_path / "last"
    last.mkdir()
    shutil.copy2(out / "signature.npz", last / "signature.npz")
    shutil.copytree(out / "train", last / "train")
    r = cli(
        "emulate",
        rec,
        "--out",
        last,
        "--select",
        "last",
        "--resume",
        "--no-gain-calibration",
        *tiny,
    )
    assert r.returncode == 0, r.stderr
    assert (
        not (last / "gain").exists()
        and "signature gain: 1.02 (given" in (last / "report.md").read_text()
    )
    assert "anticipation lead" not in r.stderr  # nothing retrained
    assert (last / "model.pt").read_bytes() == (last / "train" / "model.pt").read_bytes()
    assert len((last / "selection.csv").read_text().splitlines()) == 1
    assert json.loads((last / "selection.json").read_text())["method"] == "last"
    assert json.loads((last / "validate" / "summary.json").read_text())["config"]["n_trials"] == 60


NAN_CSV = "t,x\n" + "".join(f"{0.03 * k:.2f},{'nan' if k == 3 else 0.1}\n" for k in range(90))


@pytest.mark.parametrize(
    ("content", "extra", "match"),
    [
        (NAN_CSV, (), "NaN"),
        (None, (), "not found"),
        ("t,x\n0,0.1\n", ("--index", "-1"), "must be >= 0"),
    ],
)
def test_emulate_refuses_a_bad_recording_and_leaves_nothing(cli, tmp_path, content, extra, match):
    bad = tmp_path / "bad.csv"
    if content is not None:
        bad.write_text(content)
    out = tmp_path / "em"
    r = cli("emulate", bad, "--out", out, *extra, *QUICK)
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    assert match in r.stderr, r.stderr
    assert not out.exists()


def test_resume_keeps_the_interrupted_runs_trial_cap(cli, tmp_path):
    out = tmp_path / "t"
    assert cli("train", "--out", out, "--max-trials", "2", *FIXED).returncode == 0
    # The run is complete at its cap of 2: resuming without --max-trials does no more.
    r = cli("train", "--out", out, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "meta.json").read_text())["trials"] == 2
    r = cli("train", "--out", out, "--resume", "--max-trials", "1", "--no-progress")
    assert r.returncode == 2 and "beyond the cap of 1" in r.stderr


def _corruptions(good: bytes, tmp_path):
    """(name, bytes) of corrupted checkpoints."""
    import io
    import zipfile

    z = zipfile.ZipFile(io.BytesIO(good))
    members = {i.filename: z.read(i.filename) for i in z.infolist()}

    def rezip(change):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as out:
            for name, data in change(dict(members)).items():
                out.writestr(name, data)
        return buf.getvalue()

    def header_edit(edit):
        def change(m):
            h = json.loads(str(np.load(io.BytesIO(m["header.npy"]))))
            edit(h)
            b = io.BytesIO()
            np.save(b, np.array(json.dumps(h)))
            m["header.npy"] = b.getvalue()
            return m

        return change

    flipped = bytearray(good)
    for k in range(64):
        flipped[len(good) // 3 + 7 * k] ^= 0x5A
    weight = next(n for n in members if n.startswith("learner_"))
    return [
        ("empty", b""),
        ("truncated", good[: len(good) // 2]),
        ("flipped", bytes(flipped)),
        ("random", bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8))),
        ("missing_key", rezip(lambda m: {k: v for k, v in m.items() if k != weight})),
        ("trial_1e9", rezip(header_edit(lambda h: h.update(trial=10**9)))),
        ("nan_epsilon", rezip(header_edit(lambda h: h.update(epsilon=float("nan"))))),
        ("weights_as_strings", rezip(lambda m: {**m, weight: _npy(np.array(["a", "b"]))})),
    ]


def _npy(a):
    import io

    b = io.BytesIO()
    np.save(b, a)
    return b.getvalue()


def test_every_corrupted_checkpoint_is_refused_with_one_line(cli, tmp_path):
    src = tmp_path / "src"
    assert cli("train", "--out", src, "--max-trials", "2", *FIXED).returncode == 0
    good = (src / "checkpoint.npz").read_bytes()
    for name, data in _corruptions(good, tmp_path):
        out = tmp_path / name
        out.mkdir()
        (out / "checkpoint.npz").write_bytes(data)
        r = cli("train", "--out", out, "--resume", "--max-trials", "3", "--no-progress")
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, (
            name,
            r.stderr,
        )
        assert "checkpoint" in lines[0], (name, lines[0])
        assert not (out / "model.pt").exists()
