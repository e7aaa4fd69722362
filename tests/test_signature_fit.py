"""Fitting Markov-chain signatures to recordings, and comparing signatures."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from cyberplayer.app.signature_cli import add_signature_parser
from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game import signature as sigmod
from cyberplayer.game.signature import MarkovChainSignature, _dsp
from cyberplayer.game.signature.fit import (
    Recording,
    compare_signatures,
    fidelity_check,
    fit_signature,
    read_recordings,
    stft_codewords,
    wasserstein_1d,
)

MIRRORGAME = Path(__file__).resolve().parents[1].parent / "shared" / "reference-data" / "mirrorgame"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"error: {message}\n")


def run_cli(*argv: str) -> int:
    """Mimic the main CLI: CyberplayerError -> exit status 2."""
    parser = _Parser(prog="cyberplayer")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    add_signature_parser(sub, _Parser)
    args = parser.parse_args(list(argv))
    try:
        return int(args.func(args))
    except CyberplayerError:
        return 2


def _sine(n: int = 2000, period_samples: int = 30, amp: float = 0.3) -> np.ndarray:
    return amp * np.sin(2 * np.pi * np.arange(n) / period_samples)


def _write_csv(path: Path, t: np.ndarray, x: np.ndarray) -> Path:
    lines = ["t,x"] + [f"{a:.6f},{b:.9g}" for a, b in zip(t, x, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _noisy_recording(seed: int = 0, n: int = 2000) -> Recording:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    x = 0.2 * np.sin(2 * np.pi * 0.3 * t + 0.5 * np.sin(2 * np.pi * 0.05 * t))
    x += 0.05 * np.convolve(rng.standard_normal(n), np.ones(20) / 20, mode="same")
    return Recording("noisy", x, _dsp.finite_difference_velocity(x, DT))


# -- STFT analysis ------------------------------------------------------------------------


def test_stft_is_the_exact_counterpart_of_the_istft() -> None:
    x = np.random.default_rng(1).standard_normal(615)
    frames = stft_codewords(x)
    assert frames.shape == ((615 - 60) // 15 + 1, 60)
    y = _dsp.istft(_dsp.codewords_to_spectra(frames.T))
    np.testing.assert_allclose(y[45:-45], x[45 : y.size - 45], atol=1e-12)


# -- fitting ------------------------------------------------------------------------------


def test_fit_learns_the_known_structure_of_a_periodic_signal() -> None:
    # Period 2 hops: the frames alternate between exactly two spectra.
    x = _sine()
    rec = Recording("sine", x, _dsp.finite_difference_velocity(x, DT))
    res = fit_signature([rec], n_states=2, n_codewords=2, seed=0, equalise=False)
    sig = res.signature
    assert res.gains == (1.0,) * 31
    # The plain fit already reproduces the sine: equalisation hardly changes it.
    gains = np.array(fit_signature([rec], n_states=2, n_codewords=2, seed=0).gains)
    strong = np.abs(np.fft.rfft(_dsp.periodic_hamming() * 10 * x[:60])) > 1.0
    assert strong.sum() >= 2 and np.all(np.abs(gains[strong] - 1) < 0.02)
    assert (sig.n_states, sig.n_symbols) == (3, 2)
    frames = stft_codewords(10 * x)
    cb = sig.codebook.T
    for f in frames[:2]:
        assert np.min(np.abs(cb - f).max(axis=1)) < 1e-6
    A = sig.transition[1:, 1:]
    np.testing.assert_allclose(A, A[::-1, ::-1], atol=1e-3)
    assert A[0, 1] > 0.99 and A[1, 0] > 0.99  # deterministic alternation
    assert np.allclose(np.sort(sig.emission[1:].max(axis=1)), 1.0, atol=1e-3)
    # The silent entry state: starts there, never returns, never emits.
    assert np.all(sig.transition[:, 0] == 0) and np.all(sig.emission[0] == 0)
    # Generation reproduces the sine (amplitude and period) in the interior.
    xg, _ = sig.generate(30.0, np.random.default_rng(3))
    inner = xg[100:-100]
    assert abs(inner.std() - x.std()) / x.std() < 0.05
    spectrum = np.abs(np.fft.rfft(inner - inner.mean()))
    freq = np.fft.rfftfreq(inner.size, DT)[int(np.argmax(spectrum))]
    assert freq == pytest.approx(1 / (30 * DT), rel=0.05)


def test_fit_chooses_sizes_by_heldout_likelihood_and_matches_amplitude() -> None:
    rec = _noisy_recording()
    res = fit_signature([rec], seed=0)
    assert res.scores and all(np.isfinite(list(res.scores.values())))
    assert f"{res.n_codewords},{res.n_states}" in res.scores
    assert res.n_codewords <= 64 and res.n_states <= res.n_codewords
    xg, vg = res.signature.generate(180.0, np.random.default_rng(0))
    assert xg.std() == pytest.approx(rec.position.std(), rel=0.3)
    assert vg.std() == pytest.approx(rec.velocity.std(), rel=0.3)
    assert wasserstein_1d(vg, rec.velocity) < 0.5 * wasserstein_1d(3 * vg, rec.velocity)


def test_fit_is_reproducible_and_uses_several_recordings() -> None:
    recs = [_noisy_recording(0), _noisy_recording(1)]
    a = fit_signature(recs, n_states=4, n_codewords=8, seed=5)
    b = fit_signature(recs, n_states=4, n_codewords=8, seed=5)
    assert a.n_frames == 2 * stft_codewords(recs[0].position).shape[0]
    np.testing.assert_array_equal(a.signature.transition, b.signature.transition)
    np.testing.assert_array_equal(a.signature.codebook, b.signature.codebook)


def test_save_load_round_trip(tmp_path: Path) -> None:
    sig = fit_signature([_noisy_recording()], n_states=4, n_codewords=8).signature
    path = sig.save(tmp_path / "m.npz")
    back = sigmod.load(path)
    assert isinstance(back, MarkovChainSignature)
    np.testing.assert_array_equal(back.transition, sig.transition)
    np.testing.assert_array_equal(back.emission, sig.emission)
    np.testing.assert_array_equal(back.codebook, sig.codebook)
    x1, v1 = sig.generate(20.0, np.random.default_rng(7))
    x2, v2 = back.generate(20.0, np.random.default_rng(7))
    np.testing.assert_array_equal(x1, x2)
    np.testing.assert_array_equal(v1, v2)


def test_compare_distances() -> None:
    a, b = _noisy_recording(0), _noisy_recording(1)
    fast = Recording("fast", a.position, 2 * a.velocity)
    model = fit_signature([a], n_states=4, n_codewords=8).signature
    mats = compare_signatures([a, b, fast, model], features=["velocity", "speed"])
    m = mats["velocity"]
    assert m.shape == (4, 4) and np.allclose(m, m.T) and np.all(np.diag(m) == 0)
    assert m[0, 1] < m[0, 2]
    assert set(mats) == {"velocity", "speed"}
    with pytest.raises(CyberplayerError, match="unknown feature"):
        compare_signatures([a, b], features=["jerk"])


# -- command line ---------------------------------------------------------------------------


def test_cli_fit_csv_and_use_as_signature(tmp_path: Path) -> None:
    rec = _noisy_recording()
    csv = _write_csv(tmp_path / "rec.csv", np.arange(rec.position.size) * DT, rec.position)
    out = tmp_path / "model.npz"
    assert run_cli("signature", "fit", str(csv), "--out", str(out), "--seed", "1") == 0
    sig = sigmod.load(out)
    x, v = sig.generate(60.0, np.random.default_rng(0))
    assert x.shape == v.shape == (2010,)
    # An existing model is not replaced without --force.
    assert run_cli("signature", "fit", str(csv), "--out", str(out)) == 2
    assert (
        run_cli(
            "signature",
            "fit",
            str(csv),
            "--out",
            str(out),
            "--force",
            "--states",
            "3",
            "--codewords",
            "6",
        )
        == 0
    )
    assert sigmod.load(out).n_states == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.npz", "rec.csv"]


def test_cli_fit_resamples_a_uniform_csv_with_another_step(tmp_path: Path) -> None:
    t = np.arange(1200) * 0.05
    x = 0.2 * np.sin(2 * np.pi * 0.3 * t)
    csv = _write_csv(tmp_path / "slow.csv", t, x)
    (rec,) = read_recordings(csv)
    assert rec.position.size == round(t[-1] / DT) + 1
    assert run_cli("signature", "fit", str(csv), "--out", str(tmp_path / "m.npz")) == 0


def test_cli_fit_trajectories_csv(tmp_path: Path) -> None:
    from cyberplayer.io.files import write_trajectories

    recs = [_noisy_recording(0), _noisy_recording(1)]
    n = recs[0].position.size
    x = np.stack([np.stack([r.position for r in recs])] * 2)  # 2 trials x 2 agents
    v = np.stack([np.stack([r.velocity for r in recs])] * 2)
    path = tmp_path / "trajectories.csv"
    write_trajectories(path, np.arange(n) * DT, x, v, ["VT5", "CP"])
    assert run_cli("signature", "fit", str(path), "--out", str(tmp_path / "a.npz")) == 2
    assert (
        run_cli(
            "signature",
            "fit",
            f"{path}@CP",
            "--out",
            str(tmp_path / "a.npz"),
            "--states",
            "4",
            "--codewords",
            "8",
        )
        == 0
    )
    got = read_recordings(path, agent="1")
    assert len(got) == 2 and np.allclose(got[0].position, recs[1].position, atol=1e-6)


LABELS = ("r0.csv", "r1.csv", "m.npz")


def test_cli_compare_writes_long_distances_figure_and_meta(tmp_path: Path, codebook) -> None:
    files = []
    for seed in (0, 1):
        rec = _noisy_recording(seed)
        files.append(
            str(
                _write_csv(
                    tmp_path / f"r{seed}.csv", np.arange(rec.position.size) * DT, rec.position
                )
            )
        )
    model = tmp_path / "m.npz"
    assert (
        run_cli(
            "signature", "fit", files[0], "--out", str(model), "--states", "4", "--codewords", "8"
        )
        == 0
    )
    out = tmp_path / "cmp"
    assert (
        run_cli(
            "signature",
            "compare",
            *files,
            str(model),
            "--out",
            str(out),
            "--feature",
            "velocity",
            "--feature",
            "position",
            "--duration",
            "60",
        )
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == [
        "columns.json",
        "distances.csv",
        "distances.png",
        "meta.json",
    ]
    rows = (out / "distances.csv").read_text().splitlines()
    assert rows[0] == "feature,a,b,distance" and len(rows) == 1 + 2 * 9  # long form
    cells = [r.split(",") for r in rows[1:]]
    assert [c[:3] for c in cells[:3]] == [["velocity", "r0.csv", b] for b in LABELS]
    assert {c[0] for c in cells[9:]} == {"position"}
    assert codebook(out) == {"distances.csv": ["feature", "a", "b", "distance"]}
    dist = {(f, a, b): float(d) for f, a, b, d in cells}
    for f in ("velocity", "position"):  # a symmetric matrix, zero on its diagonal
        for a in LABELS:
            assert dist[f, a, a] == 0.0
            assert all(dist[f, a, b] == dist[f, b, a] > 0 for b in LABELS if b != a)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["kinds"] == ["recording", "recording", "model"]
    assert (out / "distances.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Existing folder is refused; one input is refused.
    assert run_cli("signature", "compare", *files, "--out", str(out)) == 2
    assert run_cli("signature", "compare", files[0], "--out", str(tmp_path / "c2")) == 2
    assert not (tmp_path / "c2").exists()


# -- bad input ------------------------------------------------------------------------------


def _bad_csvs(tmp_path: Path) -> dict[str, Path]:
    t = np.arange(400) * DT
    x = 0.2 * np.sin(t)
    out = {}
    out["short"] = _write_csv(tmp_path / "short.csv", t[:45], x[:45])  # 1.3 s < one frame
    dec = t.copy()
    dec[200] = dec[198]
    out["decreasing"] = _write_csv(tmp_path / "decreasing.csv", dec, x)
    nonuni = t.copy()
    nonuni[200:] += 0.5
    out["non-uniform"] = _write_csv(tmp_path / "nonuniform.csv", nonuni, x)
    nan = x.copy()
    nan[10] = np.nan
    out["nan"] = _write_csv(tmp_path / "nan.csv", t, nan)
    out["track"] = _write_csv(tmp_path / "track.csv", t, 3 * x)
    return out


@pytest.mark.parametrize("kind", ["short", "decreasing", "non-uniform", "nan", "track"])
def test_bad_inputs_are_refused_without_output(tmp_path: Path, kind: str) -> None:
    bad = _bad_csvs(tmp_path)[kind]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "m.npz"
    with pytest.raises(CyberplayerError) as info:
        read_recordings(bad)
    assert "\n" not in str(info.value)
    assert run_cli("signature", "fit", str(bad), "--out", str(out)) == 2
    assert list(out_dir.iterdir()) == []


def test_bad_options_are_refused(tmp_path: Path) -> None:
    rec = _noisy_recording(n=300)
    csv = _write_csv(tmp_path / "r.csv", np.arange(300) * DT, rec.position)
    out = tmp_path / "m.npz"
    assert run_cli("signature", "fit", str(csv), "--out", str(out), "--codewords", "500") == 2
    assert run_cli("signature", "fit", str(csv), "--out", str(out), "--index", "2") == 2
    assert run_cli("signature", "fit", str(tmp_path / "missing.csv"), "--out", str(out)) == 2
    assert not out.exists()
    with pytest.raises(SystemExit) as info:
        run_cli("signature", "fit", str(csv), "--out", str(out), "--states", "0")
    assert info.value.code == 2
    # Very short but valid data: fits without selection.
    short = Recording("s", rec.position[:120], rec.velocity[:120])
    res = fit_signature([short])
    assert res.n_frames == 5 and not res.scores


# -- the shared recordings ------------------------------------------------------------------


@pytest.mark.skipif(not (MIRRORGAME / "reference1.mat").is_file(), reason="no mirror-game data")
def test_cli_fit_mirrorgame_index(tmp_path: Path) -> None:
    out = tmp_path / "m.npz"
    assert (
        run_cli(
            "signature",
            "fit",
            str(MIRRORGAME / "reference2.mat"),
            "--index",
            "4",
            "--out",
            str(out),
        )
        == 0
    )
    assert (
        run_cli(
            "signature",
            "fit",
            str(MIRRORGAME / "reference2.mat"),
            "--index",
            "9",
            "--out",
            str(tmp_path / "n.npz"),
        )
        == 2
    )
    assert isinstance(sigmod.load(out), MarkovChainSignature)


@pytest.mark.skipif(not (MIRRORGAME / "reference1.mat").is_file(), reason="no mirror-game data")
def test_fidelity_on_the_18_mirrorgame_recordings() -> None:
    res = fidelity_check(MIRRORGAME, duration_s=180.0, seed=0)
    assert res["n"] == 18
    assert res["n_pass"] >= 16
    assert 0.1 < res["natural"] < 0.2
    assert res["mean_own"] <= 2 * res["natural"]


def test_equalisation_gives_a_slow_mover_its_recorded_velocity() -> None:
    mat = MIRRORGAME / "reference2.mat"
    if not mat.is_file():
        pytest.skip("../shared reference data not available")
    rec = read_recordings(mat, index=1)[0]
    rng = np.random.default_rng(2)

    def sd_ratios(sig: MarkovChainSignature) -> tuple[float, float]:
        x = np.concatenate([sig.generate(60.0, rng)[0] for _ in range(10)])
        v = _dsp.finite_difference_velocity(x, DT)
        return x.std() / rec.position.std(), v.std() / rec.velocity.std()

    plain = fit_signature([rec], seed=0, equalise=False)
    eq = fit_signature([rec], seed=0)
    # The plain fit loses a third of the velocity; equalised, both sds are within 10 %.
    assert sd_ratios(plain.signature)[1] < 0.75
    pos, vel = sd_ratios(eq.signature)
    assert abs(pos - 1) < 0.1 and abs(vel - 1) < 0.1
    np.testing.assert_array_equal(eq.signature.transition, plain.signature.transition)
    assert len(eq.gains) == 31 and max(eq.gains) > 1.5
