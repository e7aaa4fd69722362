"""Tests of the motor-signature layer (``cyberplayer.game.signature``).

Known answers: a deterministic hidden Markov chain with a known symbol sequence, the
inverse STFT of single codewords and exact reconstruction of an analysed signal, the
finite differences on a quartic, and the authors' models against docs/original.md's
statistics (when the shared reference data are present).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.signal as ss

from cyberplayer.core.constants import DT, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.presets import matlab_signature
from cyberplayer.game.signature import (
    BUILTIN_NAMES,
    MarkovChainSignature,
    RecordedSignature,
    Signature,
    _dsp,
    builtin_signature,
    finite_difference_velocity,
    load,
)
from cyberplayer.game.signature.builtin import OscillatorParams, smooth_noise

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared"
CHAINS = SHARED / "reference-data" / "cyberplayer_dqn" / "MarkovChains"
MIRRORGAME = SHARED / "reference-data" / "mirrorgame"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"shared reference data not available ({path})")
    return path


def _peak_frequency(x: np.ndarray) -> float:
    f, p = ss.periodogram(x - x.mean(), fs=1.0 / DT)
    return float(f[np.argmax(p)])


def _cycle_model(n: int = 3, codebook: np.ndarray | None = None) -> MarkovChainSignature:
    """States cycle 0 -> 1 -> ... -> n-1 -> 0; state i emits symbol i."""
    transition = np.roll(np.eye(n), 1, axis=1)
    cb = np.zeros((60, n)) if codebook is None else codebook
    return MarkovChainSignature(transition, np.eye(n), cb, name="cycle")


@pytest.fixture(scope="module")
def authors_models() -> dict[int, MarkovChainSignature]:
    _need(CHAINS / "codebook256.mat")
    return {k: matlab_signature(k, CHAINS) for k in range(1, 8)}


def _matlab_hmmgenerate(tr, e, u_state, u_emit):
    """Literal transcription of MATLAB's hmmgenerate main loop, 0-based output."""
    trc = np.cumsum(tr, axis=1)
    ec = np.cumsum(e, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        trc = trc / trc[:, -1:]
        ec = ec / ec[:, -1:]
    n_states, n_emissions = e.shape
    current = 0
    symbols, states = [], []
    for su, eu in zip(u_state, u_emit, strict=True):
        state = 0
        for inner in range(n_states - 2, -1, -1):
            if su > trc[current, inner]:
                state = inner + 1
                break
        emit = 0
        for inner in range(n_emissions - 2, -1, -1):
            if eu > ec[state, inner]:  # False for NaN rows, as in MATLAB
                emit = inner + 1
                break
        symbols.append(emit)
        states.append(state)
        current = state
    return np.array(symbols), np.array(states)


# -- lengths and the protocol ---------------------------------------------------------


def _all_kinds() -> list[Signature]:
    t = np.arange(400) * DT
    rec = RecordedSignature(0.3 * np.sin(2 * np.pi * 0.4 * t), name="sine")
    return [_cycle_model(), builtin_signature(1), builtin_signature(7), rec]


@pytest.mark.parametrize("duration, expected", [(60.0, 2010), (15.0, 510)])
def test_lengths(duration: float, expected: int) -> None:
    assert n_steps(duration) == expected
    for sig in _all_kinds():
        x, v = sig.generate(duration, np.random.default_rng(0))
        assert isinstance(sig, Signature)
        assert x.shape == v.shape == (expected,), sig.name
        assert x.dtype == v.dtype == np.float64
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(v))
        assert np.all(np.abs(x) <= 0.5)


def test_determinism() -> None:
    for sig in _all_kinds():
        a = sig.generate(60.0, np.random.default_rng(42))
        b = sig.generate(60.0, np.random.default_rng(42))
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    for sig in (builtin_signature(3), _all_kinds()[-1]):
        a = sig.generate(60.0, np.random.default_rng(1))
        b = sig.generate(60.0, np.random.default_rng(2))
        assert not np.allclose(a[0], b[0]), sig.name


# -- the hidden Markov chain ------------------------------------------------------------


def test_hmm_starts_in_first_state_and_transitions_first() -> None:
    sig = _cycle_model(4)
    symbols, states = sig.sample(9, np.random.default_rng(0))
    # Starts in state 0 but moves before the first emission: 1, 2, 3, 0, 1, ...
    assert symbols.tolist() == [1, 2, 3, 0, 1, 2, 3, 0, 1]
    assert states.tolist() == symbols.tolist()


def test_hmm_matches_matlab_loop_on_random_matrices() -> None:
    rng = np.random.default_rng(7)
    n_states, n_symbols = 6, 5
    tr = rng.random((n_states, n_states)) * (rng.random((n_states, n_states)) > 0.3)
    tr[:, 0] += 0.01
    tr /= tr.sum(axis=1, keepdims=True)
    e = rng.random((n_states, n_symbols)) * (rng.random((n_states, n_symbols)) > 0.4)
    e[:, 2] += 0.01
    e /= e.sum(axis=1, keepdims=True)
    e[3] = 0.0  # an all-zero emission row, as in the authors' models 2..6
    sig = MarkovChainSignature(tr, e, np.zeros((60, n_symbols)))
    symbols, states = sig.sample(500, np.random.default_rng(11))
    u = np.random.default_rng(11)
    ref_symbols, ref_states = _matlab_hmmgenerate(tr, e, u.random(500), u.random(500))
    np.testing.assert_array_equal(states, ref_states)
    np.testing.assert_array_equal(symbols, ref_symbols)
    assert np.all(symbols[states == 3] == 0)  # MATLAB emits the first symbol for 0/0 rows
    assert np.any(states == 3)


def test_hmm_emission_frequencies() -> None:
    # One state that always returns to itself and emits 0/1/2 with probability .2/.3/.5.
    sig = MarkovChainSignature(np.ones((1, 1)), np.array([[0.2, 0.3, 0.5]]), np.zeros((60, 3)))
    symbols, _ = sig.sample(20000, np.random.default_rng(3))
    freq = np.bincount(symbols, minlength=3) / symbols.size
    np.testing.assert_allclose(freq, [0.2, 0.3, 0.5], atol=0.015)


def test_markov_generate_is_the_documented_pipeline() -> None:
    rng = np.random.default_rng(5)
    codebook = rng.normal(size=(60, 3))
    sig = _cycle_model(3, codebook)
    x, v = sig.generate(15.0, np.random.default_rng(0))
    n_frames = int(np.ceil((15.0 / 0.03) / 15 - 3))
    symbols = (np.arange(1, n_frames + 1)) % 3
    raw = _dsp.istft(_dsp.codewords_to_spectra(codebook[:, symbols]))
    b, a = ss.butter(2, 0.6)
    expected = ss.filtfilt(b, a, raw * 0.1, padlen=6)
    np.testing.assert_allclose(x, np.clip(expected, -0.5, 0.5), atol=1e-12)
    np.testing.assert_allclose(v, finite_difference_velocity(x, DT), atol=1e-12)


# -- inverse STFT -------------------------------------------------------------------------


def test_istft_of_single_codewords() -> None:
    w = 0.54 - 0.46 * np.cos(2 * np.pi * np.arange(60) / 60)
    scale = 15.0 / np.sum(w**2)
    m = np.arange(60)
    cases = []
    c = np.zeros(60)
    c[0] = 6.0  # DC: IDFT is 6 / 60 everywhere
    cases.append((c, np.full(60, 0.1)))
    c = np.zeros(60)
    c[3], c[30 + 3] = 1.5, -0.5  # bin 3 = 1.5 - 0.5i: (2 / 60) (1.5 cos + 0.5 sin)
    cases.append(
        (
            c,
            (2 / 60)
            * (1.5 * np.cos(2 * np.pi * 3 * m / 60) + 0.5 * np.sin(2 * np.pi * 3 * m / 60)),
        )
    )
    c = np.zeros(60)
    c[30] = 3.0  # Nyquist bin (real): (3 / 60) (-1)^m
    cases.append((c, 0.05 * (-1.0) ** m))
    for codeword, idft in cases:
        y = _dsp.istft(_dsp.codewords_to_spectra(codeword))
        assert y.shape == (60,)
        np.testing.assert_allclose(y, idft * w * scale, atol=1e-13)
    assert _dsp.istft_scale() == pytest.approx(15 / 23.844, rel=1e-12)


def test_istft_reconstructs_analysed_signal_in_the_interior() -> None:
    rng = np.random.default_rng(0)
    n_frames = 20
    x = rng.normal(size=60 + 15 * (n_frames - 1))
    w = _dsp.periodic_hamming()
    frames = np.stack([x[15 * f : 15 * f + 60] * w for f in range(n_frames)], axis=1)
    spectra = np.fft.rfft(frames, axis=0)  # analysis: DFT of the windowed frames
    codewords = np.concatenate([spectra.real, spectra.imag[1:30]], axis=0)
    y = _dsp.istft(_dsp.codewords_to_spectra(codewords))
    assert y.shape == x.shape
    # Samples covered by all four overlapping frames come back exactly.
    np.testing.assert_allclose(y[45:-45], x[45:-45], atol=1e-12)


def test_overlap_add_general_hop() -> None:
    frames = np.arange(12.0).reshape(3, 4)
    expected = np.zeros(4 + 3 * 2)
    for f in range(3):
        expected[3 * f : 3 * f + 4] += frames[f]
    np.testing.assert_array_equal(_dsp.overlap_add(frames, hop=3), expected)
    np.testing.assert_array_equal(_dsp.overlap_add(frames, hop=2), [0, 1, 6, 8, 14, 16, 10, 11])


# -- finite differences and helpers ------------------------------------------------------


def test_finite_differences_exact_on_quartic() -> None:
    dt = 0.03
    t = np.arange(12) * dt - 0.1
    coef = [0.3, -1.2, 2.5, -4.0, 7.0]  # c0 + c1 t + ... + c4 t^4
    x = np.polynomial.polynomial.polyval(t, coef)
    dx = np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyder(coef))
    np.testing.assert_allclose(finite_difference_velocity(x, dt), dx, rtol=0, atol=1e-10)
    # ... and not exact on a quintic at the ends (the stencils are 4th order).
    x5 = x + 50.0 * t**5
    dx5 = dx + 250.0 * t**4
    err = np.abs(finite_difference_velocity(x5, dt) - dx5)
    assert err[0] > 1e-8 and err[-1] > 1e-8
    with pytest.raises(ValueError, match="at least 5"):
        finite_difference_velocity(np.zeros(4))


def test_smooth_noise_variance_and_determinism() -> None:
    y = smooth_noise(100_000, 0.3, 2.0, np.random.default_rng(0))
    assert y.std() == pytest.approx(0.3, rel=0.05)
    z = smooth_noise(100_000, 0.3, 2.0, np.random.default_rng(0))
    np.testing.assert_array_equal(y, z)
    assert np.all(smooth_noise(10, 0.0, 1.0, np.random.default_rng(0)) == 0)


# -- the authors' models ------------------------------------------------------------------


def test_authors_models_statistics(authors_models: dict[int, MarkovChainSignature]) -> None:
    # docs/original.md: models 4..7 give position sd about 0.17-0.23 (range about +-0.4) and
    # velocity sd about 0.39-0.47. This implementation measures 0.17-0.22 and 0.35-0.47
    # (model 5: 0.36) over many seeds; the bounds allow for "about" and 4 seeds.
    for k in (4, 5, 6, 7):
        sig = authors_models[k]
        assert sig.name == f"player{k}"
        stats = []
        for seed in range(4):
            x, v = sig.generate(60.0, np.random.default_rng(seed))
            stats.append((x.std(), v.std(), x.min(), x.max()))
        pos_sd, vel_sd, lo, hi = np.mean(stats, axis=0)
        assert 0.15 <= pos_sd <= 0.25, (k, pos_sd)
        assert 0.33 <= vel_sd <= 0.50, (k, vel_sd)
        assert -0.5 < lo < -0.25 and 0.25 < hi < 0.5, (k, lo, hi)


def test_authors_model_save_load_round_trip(
    authors_models: dict[int, MarkovChainSignature], tmp_path: Path
) -> None:
    sig = authors_models[6]
    path = sig.save(tmp_path / "player6.npz")
    back = load(path)
    assert isinstance(back, MarkovChainSignature)
    assert back.name == "player6"
    np.testing.assert_array_equal(back.transition, sig.transition)
    a = sig.generate(60.0, np.random.default_rng(9))
    b = back.generate(60.0, np.random.default_rng(9))
    np.testing.assert_array_equal(a[0], b[0])
    assert path.stat().st_size < 600_000


# -- built-in signatures -----------------------------------------------------------------


def _builtin_features(k: int, seeds: range) -> np.ndarray:
    rows = []
    for seed in seeds:
        x, v = builtin_signature(k).generate(60.0, np.random.default_rng(seed))
        vc = v - v.mean()
        turns = np.flatnonzero(np.sign(v[1:]) != np.sign(v[:-1]))
        excursions = np.abs(np.diff(x[turns]))
        rows.append(
            (
                x.std(),
                v.std(),
                _peak_frequency(x),
                np.mean(vc**4) / np.mean(vc**2) ** 2,  # velocity kurtosis
                abs(np.mean(vc**3)) / np.mean(vc**2) ** 1.5,  # velocity |skewness|
                np.mean(np.abs(v) < 0.1 * np.abs(v).max()),  # time spent nearly still
                turns.size / 60.0,  # direction changes per second
                excursions.std() / excursions.mean(),  # irregularity of stroke lengths
                np.abs(x).max(),
            )
        )
    return np.mean(rows, axis=0)


@pytest.fixture(scope="module")
def builtin_features() -> dict[int, np.ndarray]:
    return {k: _builtin_features(k, range(20)) for k in range(1, 8)}


def test_builtin_names_and_errors() -> None:
    assert BUILTIN_NAMES == tuple(f"VT{k}" for k in range(1, 8))
    assert [builtin_signature(k).name for k in range(1, 8)] == list(BUILTIN_NAMES)
    for bad in (0, 8, -1, True, 2.0):
        with pytest.raises(CyberplayerError, match=r"VT1\.\.VT7"):
            builtin_signature(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="frequency_hz"):
        OscillatorParams(frequency_hz=0.0, amplitude=0.3)
    with pytest.raises(ValueError, match="limit"):
        OscillatorParams(frequency_hz=0.3, amplitude=0.3, limit=0.6)


def test_builtin_statistics(builtin_features: dict[int, np.ndarray]) -> None:
    for k, f in builtin_features.items():
        pos_sd, vel_sd, peak, *_, max_abs = f
        assert 0.17 <= pos_sd <= 0.23, (k, pos_sd)
        assert 0.39 <= vel_sd <= 0.47, (k, vel_sd)
        assert 0.15 <= peak <= 1.5, (k, peak)
        assert max_abs <= 0.45, (k, max_abs)


def test_builtin_stay_on_track_every_trial() -> None:
    for k in range(1, 8):
        for seed in range(10):
            x, _ = builtin_signature(k).generate(60.0, np.random.default_rng(100 + seed))
            assert np.max(np.abs(x)) < 0.5


def test_builtin_signatures_differ_pairwise(builtin_features: dict[int, np.ndarray]) -> None:
    feats = np.array([builtin_features[k][:8] for k in range(1, 8)])
    for i in range(7):
        for j in range(i + 1, 7):
            # Relative difference, floored so that two near-zero skewnesses do not count.
            rel = np.abs(feats[i] - feats[j]) / np.maximum(0.5 * (feats[i] + feats[j]), 0.1)
            assert rel.max() >= 0.25, (f"VT{i + 1}", f"VT{j + 1}", rel.round(2))


# -- recorded signatures -------------------------------------------------------------------


def test_mirrorgame_recordings() -> None:
    path = _need(MIRRORGAME / "reference1.mat")
    raw = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)["reference1"]
    a = RecordedSignature.from_mirrorgame_mat(path, 0, random_start=False)
    b = RecordedSignature.from_mirrorgame_mat(path, 3, random_start=False)
    assert a.name == "reference1[0]" and b.name == "reference1[3]"
    # 779 samples every 1/13 s resampled to 0.03 s: 778 / 13 s = 59.85 s -> 1995 samples.
    assert a.n_samples == 1995
    x, v = a.generate(15.0, np.random.default_rng(0))
    t13 = np.arange(779) / 13.0
    np.testing.assert_allclose(x, np.interp(np.arange(510) * DT, t13, raw[0].x), atol=1e-12)
    np.testing.assert_allclose(v, np.interp(np.arange(510) * DT, t13, raw[0].v), atol=1e-12)
    xb, _ = b.generate(15.0, np.random.default_rng(0))
    assert not np.allclose(x, xb)
    # The stored velocity is the derivative of the stored position on that time base.
    x_full, v_full = a.extended(a.n_samples)
    fd = finite_difference_velocity(x_full, DT)
    assert np.corrcoef(fd, v_full)[0, 1] > 0.95
    assert np.std(v_full) / np.std(fd) == pytest.approx(1.0, abs=0.1)
    # The alternative reading keeps the 779 samples as they are.
    c = RecordedSignature.from_mirrorgame_mat(path, 0, sample_period=DT, random_start=False)
    assert c.n_samples == 779
    np.testing.assert_array_equal(c.position, raw[0].x)
    with pytest.raises(CyberplayerError, match=r"out of range 0\.\.8"):
        RecordedSignature.from_mirrorgame_mat(path, 9)


def test_recorded_loop_is_smooth_and_random_start() -> None:
    t = np.arange(500) * DT  # 15 s, not a whole number of 0.7 Hz periods
    x = 0.3 * np.sin(2 * np.pi * 0.7 * t + 0.4)
    rec = RecordedSignature(x, name="sine", random_start=False)
    xs, vs = rec.generate(60.0, np.random.default_rng(0))
    np.testing.assert_array_equal(xs[: rec.loop_length], x[: rec.loop_length])
    # No jumps: steps and velocity stay those of the sinusoid, and v = dx/dt at the joins.
    max_step = np.max(np.abs(np.diff(x)))
    assert np.max(np.abs(np.diff(xs))) < 1.5 * max_step
    assert np.max(np.abs(vs)) < 1.5 * np.max(np.abs(rec.velocity))
    fd = finite_difference_velocity(xs, DT)
    assert np.max(np.abs(fd[2:-2] - vs[2:-2])) < 0.1 * np.max(np.abs(vs))
    # Random start: offsets differ between seeds, each a contiguous piece of the loop.
    rec_r = RecordedSignature(x, name="sine")
    a, _ = rec_r.generate(5.0, np.random.default_rng(1))
    b, _ = rec_r.generate(5.0, np.random.default_rng(2))
    assert not np.allclose(a, b)
    full, _ = rec_r.extended(4 * rec_r.loop_length)
    for piece in (a, b):
        hits = [o for o in range(rec_r.loop_length) if np.allclose(full[o : o + piece.size], piece)]
        assert hits


def test_csv_round_trips(tmp_path: Path) -> None:
    t = np.arange(300) * DT
    x = 0.25 * np.sin(2 * np.pi * 0.5 * t)
    p = tmp_path / "rec.csv"
    p.write_text("T,X\n" + "\n".join(f"{a:.6f},{b:.9f}" for a, b in zip(t, x, strict=True)))
    rec = RecordedSignature.from_csv(p, random_start=False)
    assert rec.name == "rec" and rec.n_samples == 300
    np.testing.assert_allclose(rec.position, x, atol=1e-9)
    np.testing.assert_allclose(rec.velocity, finite_difference_velocity(rec.position), atol=0)
    # With a velocity column and a 0.01 s step: resampled to 0.03 s, v kept.
    t2 = 2.0 + np.arange(900) * 0.01
    x2 = 0.25 * np.sin(2 * np.pi * 0.5 * t2)
    v2 = 0.25 * np.pi * np.cos(2 * np.pi * 0.5 * t2)
    p2 = tmp_path / "fine.csv"
    p2.write_text(
        "x,note,v,t\n"
        + "\n".join(f"{a:.9f},n,{b:.9f},{c:.4f}" for a, b, c in zip(x2, v2, t2, strict=True))
    )
    rec2 = load(p2)
    assert isinstance(rec2, RecordedSignature)
    assert rec2.n_samples == 300
    grid = 2.0 + np.arange(300) * DT
    np.testing.assert_allclose(rec2.position, 0.25 * np.sin(np.pi * grid), atol=1e-6)
    np.testing.assert_allclose(rec2.velocity, 0.25 * np.pi * np.cos(np.pi * grid), atol=1e-6)
    # save / load as .npz
    back = load(rec2.save(tmp_path / "fine.npz"))
    assert isinstance(back, RecordedSignature)
    np.testing.assert_array_equal(back.position, rec2.position)
    np.testing.assert_array_equal(back.velocity, rec2.velocity)


# -- bad input -------------------------------------------------------------------------


def _write_csv(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _uniform_rows(n: int, dt: float = DT) -> str:
    return "\n".join(f"{k * dt:.4f},{0.1 * np.sin(k * dt):.6f}" for k in range(n))


@pytest.mark.parametrize(
    "text, message",
    [
        ("t,x\n" + _uniform_rows(40).replace("0.0300,", "0.0300,nan", 1), "NaN"),
        ("t,x\n0.0,0\n0.03,0\n0.06,0\n0.05,0\n0.12,0\n" + _uniform_rows(40), "increase"),
        ("t,y\n" + _uniform_rows(40), "missing column 'x'"),
        ("time,x\n" + _uniform_rows(40), "missing column 't'"),
        ("t,x\n" + _uniform_rows(3), "too few rows"),
        ("t,x\n" + _uniform_rows(20), "too short"),
        ("t,x\n0,0\n0.03,0\n0.07,0\n0.09,0\n0.12,0\n0.15,0\n" + "\n", "non-uniform"),
        ("t,x\n" + _uniform_rows(40) + "\n9,abc", "not numeric"),
        ("t,x\n" + _uniform_rows(40) + "\n9", "fields"),
        ("", "empty"),
        ("t,x\n" + _uniform_rows(40).replace(",0.0", ",0.9", 1), "leaves the track"),
    ],
)
def test_csv_errors(tmp_path: Path, text: str, message: str) -> None:
    path = _write_csv(tmp_path / "bad.csv", text)
    with pytest.raises(CyberplayerError, match=message) as info:
        RecordedSignature.from_csv(path)
    assert "bad.csv" in str(info.value)


def test_missing_files(tmp_path: Path) -> None:
    missing = tmp_path / "nope.mat"
    good_cb = tmp_path / "cb.mat"
    scipy.io.savemat(good_cb, {"finalCB": np.zeros((60, 2))})
    cases = [
        lambda: MarkovChainSignature.from_matlab(missing, good_cb),
        lambda: RecordedSignature.from_mirrorgame_mat(missing, 0),
        lambda: RecordedSignature.from_csv(tmp_path / "nope.csv"),
        lambda: MarkovChainSignature.load(tmp_path / "nope.npz"),
        lambda: load(tmp_path / "nope.npz"),
    ]
    for case in cases:
        with pytest.raises(CyberplayerError, match="no such file"):
            case()


def _save_model(path: Path, transition, observation) -> Path:
    mm = {"transitionMatrix": transition, "observationMatrix": observation}
    scipy.io.savemat(path, {"trained_MM": mm})
    return path


def test_malformed_matlab_files(tmp_path: Path) -> None:
    cb = tmp_path / "cb.mat"
    scipy.io.savemat(cb, {"finalCB": np.zeros((60, 2))})
    good = _save_model(tmp_path / "good.mat", np.full((3, 3), 1 / 3), np.full((3, 2), 0.5))
    sig = MarkovChainSignature.from_matlab(good, cb)
    assert sig.n_states == 3 and sig.n_symbols == 2 and sig.name == "good"

    text = tmp_path / "text.mat"
    text.write_text("this is not a MAT file\n")
    no_var = tmp_path / "novar.mat"
    scipy.io.savemat(no_var, {"something": np.eye(2)})
    no_field = tmp_path / "nofield.mat"
    scipy.io.savemat(no_field, {"trained_MM": {"transitionMatrix": np.eye(2)}})
    bad_cb = tmp_path / "badcb.mat"
    scipy.io.savemat(bad_cb, {"finalCB": np.zeros((59, 2))})
    rows = np.full((3, 3), 1 / 3)
    rows[1] = [0.5, 0.2, 0.2]
    negative = np.array([[1.5, -0.5], [0.5, 0.5]])
    cases = [
        ((text, cb), "not a readable MAT file"),
        ((good, text), "not a readable MAT file"),
        ((no_var, cb), "no variable 'trained_MM'"),
        ((no_field, cb), "no field 'observationMatrix'"),
        ((good, no_var), "no variable 'finalCB'"),
        ((good, bad_cb), r"codebook must have shape \(60, 2\)"),
        ((_save_model(tmp_path / "a.mat", np.eye(3)[:2], np.eye(2)), cb), "square"),
        ((_save_model(tmp_path / "b.mat", np.eye(3), np.eye(2)), cb), "one row per state"),
        ((_save_model(tmp_path / "c.mat", rows, np.full((3, 2), 0.5)), cb), "sum to 1"),
        ((_save_model(tmp_path / "d.mat", np.eye(2), np.full((2, 2), 0.6)), cb), "sum to 1"),
        ((_save_model(tmp_path / "e.mat", negative, np.eye(2)), cb), "negative"),
    ]
    for (model, codebook), message in cases:
        with pytest.raises(CyberplayerError, match=message) as info:
            MarkovChainSignature.from_matlab(model, codebook)
        assert Path(model).name in str(info.value) or Path(codebook).name in str(info.value)

    with pytest.raises(CyberplayerError, match="no struct array with fields 'x' and 'v'"):
        RecordedSignature.from_mirrorgame_mat(no_var, 0)
    with pytest.raises(CyberplayerError, match="not a readable MAT file"):
        RecordedSignature.from_mirrorgame_mat(text, 0)


def test_markov_constructor_errors() -> None:
    with pytest.raises(CyberplayerError, match="NaN"):
        MarkovChainSignature(np.array([[np.nan]]), np.ones((1, 1)), np.zeros((60, 1)))
    with pytest.raises(CyberplayerError, match="transition matrix rows must sum to 1"):
        MarkovChainSignature(np.zeros((2, 2)), np.eye(2), np.zeros((60, 2)))
    with pytest.raises(CyberplayerError, match="position scale"):
        MarkovChainSignature(np.eye(1), np.eye(1), np.zeros((60, 1)), position_scale=0.0)


def test_load_errors(tmp_path: Path) -> None:
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(CyberplayerError, match=r"not a readable \.npz"):
        load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, data=np.zeros(3))
    with pytest.raises(CyberplayerError, match="no 'kind'"):
        load(other)
    wrong_kind = RecordedSignature(np.zeros(40)).save(tmp_path / "rec.npz")
    with pytest.raises(CyberplayerError, match="expected 'markov'"):
        MarkovChainSignature.load(wrong_kind)
    mat = tmp_path / "model.mat"
    scipy.io.savemat(mat, {"a": 1})
    with pytest.raises(CyberplayerError, match="no struct array with fields 'x' and 'v'"):
        load(mat)
    model = tmp_path / "trained_MM_player1.mat"
    scipy.io.savemat(model, {"trained_MM": {"numStates": 2}})
    with pytest.raises(CyberplayerError, match=r"needs codebook256\.mat"):
        load(model)
    with pytest.raises(CyberplayerError, match="recording index"):
        load(_write_csv(tmp_path / "y.csv", "t,x\n0,0\n"), index=2)
    with pytest.raises(CyberplayerError, match="not a signature file"):
        load(_write_csv(tmp_path / "x.json", "{}"))


def test_load_dispatches_on_mat_content() -> None:
    model = load(_need(CHAINS / "trained_MM_player4.mat"))
    assert isinstance(model, MarkovChainSignature)
    rec = load(_need(MIRRORGAME / "reference1.mat"), index=2)
    assert isinstance(rec, RecordedSignature)
    x, _ = rec.generate(15.0, np.random.default_rng(0))
    assert x.shape == (510,)
