"""Known-answer tests of the validation metrics (cyberplayer.analysis.metrics)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import butter, filtfilt
from scipy.stats import wasserstein_distance

from cyberplayer.analysis import metrics as m
from cyberplayer.core.constants import DT, n_steps
from cyberplayer.core.errors import CyberplayerError

N = n_steps(60.0)  # 2010 samples, a validation trial
T = np.arange(N) * DT
F = 0.23  # Hz, a VT's dominant frequency; 1/(F DT) is not an integer (no exact aliasing)
W = 2 * np.pi * F


def smooth_noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Band-limited random motion resembling a player's position (~0.1-0.3 Hz)."""
    b, a = butter(2, 0.02)
    x = filtfilt(b, a, rng.normal(size=shape), axis=-1)
    return 0.1 * x / x.std(axis=-1, keepdims=True)


def damoco_fbtrt(theta: np.ndarray, nfft: int = 1000) -> tuple[np.ndarray, int]:
    """Plain transcription of DAMOCO co_fbtrT (loops, one signal): the reference."""
    idx = np.nonzero(np.diff(np.floor(theta / (2 * np.pi))) > 0)[0]
    seg = theta[idx[0] : idx[-1] + 1]
    npt = seg.size
    c = (npt + 1) / (npt - 1)
    k_max = min(nfft, theta.size // 2, npt // 2)
    s = np.zeros(k_max, dtype=complex)
    h = np.zeros(k_max)
    acc = 0.0
    for k in range(1, k_max + 1):
        s[k - 1] = np.sum(np.exp(-1j * k * seg)) / npt
        acc += abs(s[k - 1]) ** 2 - 1.0 / npt
        h[k - 1] = k / npt - c * acc
    best = int(np.argmin(h)) + 1
    phi = theta.copy()
    for k in range(1, best + 1):
        phi += 2 * np.imag(s[k - 1] * (np.exp(1j * k * theta) - 1) / k)
    return phi, best


# --------------------------------------------------------------------------- RMS


def test_rms_identical_and_offset() -> None:
    x = 0.1 * np.sin(W * T)
    assert m.rms_error(x, x) == 0.0
    assert m.rms_error(x + 0.05, x) == pytest.approx(0.05)
    # RMS of a sinusoid of amplitude A is A / sqrt(2).
    # (not a whole number of periods in 60 s, hence the tolerance)
    assert m.rms_error(x, np.zeros_like(x)) == pytest.approx(0.1 / np.sqrt(2), rel=1e-2)


def test_rms_vectorised() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 3, 4, 50))
    out = m.rms_error(a, b)
    assert isinstance(out, np.ndarray) and out.shape == (3, 4)
    assert out[1, 2] == pytest.approx(np.sqrt(np.mean((a[1, 2] - b[1, 2]) ** 2)))


# --------------------------------------------------------------------------- cross-covariance


@pytest.mark.parametrize("delay_s", [0.3, -0.3, 0.09, 0.0])
def test_cross_covariance_lag_sign(delay_s: float) -> None:
    ref = 0.1 * np.sin(W * T) + 0.05 * np.sin(2.3 * W * T)
    player = 0.1 * np.sin(W * (T - delay_s)) + 0.05 * np.sin(2.3 * W * (T - delay_s))
    xc = m.cross_covariance(ref, player)
    # player(t) = reference(t - d): lagging behind by d gives lag_s = -d.
    assert xc.lag_s == pytest.approx(-delay_s, abs=1e-9)
    assert xc.K > 0.99
    assert xc.curve.shape == (101,) and xc.lags_s.shape == (101,)
    assert xc.lags_s[0] == pytest.approx(-1.5) and xc.lags_s[-1] == pytest.approx(1.5)


def test_cross_covariance_shifted_samples() -> None:
    # white noise: a sharp covariance peak (a very smooth signal's flat peak can move by a
    # sample, since the overlap shrinks with the lag)
    orig = np.random.default_rng(1).normal(size=N + 10)
    player = orig[:-10]  # player(n) = orig(n)
    ref = orig[10:]  # ref(n) = orig(n + 10)
    xc = m.cross_covariance(ref, player)
    # player(n) = ref(n - 10): it lags by 10 samples = 0.3 s.
    assert xc.lag_s == pytest.approx(-0.3)


def test_cross_covariance_identical() -> None:
    x = smooth_noise(np.random.default_rng(2), (N,))
    xc = m.cross_covariance(x, x)
    assert xc.K == pytest.approx(1.0)
    assert xc.lag_s == 0.0
    assert np.max(xc.curve) == pytest.approx(1.0)


def test_cross_covariance_matches_xcov_definition() -> None:
    rng = np.random.default_rng(3)
    y, x = rng.normal(size=(2, 300))
    xc = m.cross_covariance(y, x, max_lag_s=0.3)  # L = 10
    yt, xt = y - y.mean(), x - x.mean()
    norm = np.sqrt(np.sum(yt**2) * np.sum(xt**2))
    for i, lag in enumerate(range(-10, 11)):
        if lag >= 0:
            c = np.sum(yt[lag:] * xt[: 300 - lag])
        else:
            c = np.sum(yt[: 300 + lag] * xt[-lag:])
        assert xc.curve[i] == pytest.approx(c / norm, abs=1e-12)


def test_cross_covariance_independent_noise_small() -> None:
    rng = np.random.default_rng(4)
    y, x = rng.normal(size=(2, N))
    assert m.cross_covariance(y, x).K < 0.15


def test_cross_covariance_vectorised_and_constant() -> None:
    rng = np.random.default_rng(5)
    y = smooth_noise(rng, (3, 2, N))
    x = smooth_noise(rng, (3, 2, N))
    xc = m.cross_covariance(y, x)
    assert isinstance(xc.K, np.ndarray) and xc.K.shape == (3, 2)
    assert xc.curve.shape == (3, 2, 101)
    single = m.cross_covariance(y[2, 1], x[2, 1])
    assert xc.K[2, 1] == pytest.approx(single.K)
    assert xc.lag_s[2, 1] == pytest.approx(single.lag_s)
    flat = m.cross_covariance(np.ones(N), x[0, 0])
    assert np.isnan(flat.K) and np.isnan(flat.lag_s)


def test_cross_covariance_too_short() -> None:
    with pytest.raises(CyberplayerError, match="too short"):
        m.cross_covariance(np.arange(100.0), np.arange(100.0))
    m.cross_covariance(np.arange(101.0), np.arange(101.0))  # exactly 2 L + 1 is fine
    with pytest.raises(ValueError, match="max_lag_s"):
        m.cross_covariance(np.arange(300.0), np.arange(300.0), max_lag_s=-1.0)


# --------------------------------------------------------------------------- phase


def test_wrap_angle_range() -> None:
    a = np.linspace(-20, 20, 1001)
    w = m.wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    assert np.allclose(np.exp(1j * w), np.exp(1j * a))


def test_hilbert_protophase_of_sinusoid() -> None:
    theta = m.hilbert_protophase(0.2 + 0.1 * np.cos(W * T))
    inner = np.diff(theta)[100:-100]
    assert np.mean(inner) == pytest.approx(W * DT, rel=1e-3)
    # not a whole number of periods in the window: the FFT-based transform ripples a little
    assert np.allclose(inner, W * DT, rtol=0.1)
    # cos starts at phase 0
    assert abs(m.wrap_angle(theta[N // 2] - W * T[N // 2])) < 0.01


def test_protophase_to_phase_recovers_uniform_phase() -> None:
    phi = W * T
    theta = phi + 0.5 * np.sin(phi)  # nonuniform rotation
    tr = m.phase_transform(theta)
    assert np.abs(theta - phi).max() > 0.49
    assert np.abs(tr.phase - phi).max() < 0.02
    # uniform growth: the phase velocity is nearly constant, the protophase's is not
    assert np.std(np.diff(tr.phase)) / np.mean(np.diff(tr.phase)) < 0.05
    assert np.std(np.diff(theta)) / np.mean(np.diff(theta)) > 0.3
    assert isinstance(tr.n_harmonics, int | np.integer) and tr.n_harmonics >= 3


def test_protophase_to_phase_wrapped_input_same_phase_mod_2pi() -> None:
    phi = W * T
    theta = phi + 0.4 * np.sin(phi + 0.3)
    a = m.protophase_to_phase(theta)
    b = m.protophase_to_phase(np.mod(theta, 2 * np.pi))
    assert np.allclose(np.exp(1j * a), np.exp(1j * b), atol=1e-9)


def test_protophase_to_phase_matches_damoco_loop() -> None:
    theta = m.hilbert_protophase(smooth_noise(np.random.default_rng(6), (5, N)))
    tr = m.phase_transform(theta)
    for i in range(5):
        ref, best = damoco_fbtrt(theta[i])
        assert tr.n_harmonics[i] == best
        assert np.allclose(tr.phase[i], ref, atol=1e-10)


def test_protophase_to_phase_max_harmonics_and_short() -> None:
    phi = W * T
    theta = phi + 0.5 * np.sin(phi)
    one = m.phase_transform(theta, max_harmonics=1)
    assert one.n_harmonics == 1 and one.coefficients.shape == (1,)
    # a protophase with less than one full period is left unchanged
    short = np.linspace(0.1, 1.5 * np.pi, 200)
    tr = m.phase_transform(short)
    assert tr.n_harmonics == 0 and np.array_equal(tr.phase, short)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="max_harmonics"):
            m.phase_transform(theta, max_harmonics=bad)  # type: ignore[arg-type]


def test_phase_of_nonsinusoidal_oscillation_is_uniform() -> None:
    x = np.sin(W * T) + 0.4 * np.sin(2 * W * T + 0.5)
    ph = m.phase(x)[200:-200]
    proto = m.hilbert_protophase(x)[200:-200]
    assert np.std(np.diff(ph)) < 0.5 * np.std(np.diff(proto))


# --------------------------------------------------------------------------- relative phase


@pytest.mark.parametrize("offset", [0.2, -0.5, 1.0, 3.0])
def test_relative_phase_error_known_offset(offset: float) -> None:
    # a slowly frequency-modulated oscillation (a pure sinusoid aliases, see phase_transform)
    base = W * T + 0.5 * np.sin(2 * np.pi * 0.013 * T)
    player = 0.1 * np.sin(base)
    ref = 0.1 * np.sin(base + offset)  # the reference is ahead by `offset`
    err = m.relative_phase_error(ref, player)
    # the ends of the 60 s window limit the accuracy to about 0.01 rad
    assert err.circular_mean == pytest.approx(offset, abs=0.02)
    assert err.plain_mean == pytest.approx(offset, abs=0.02)
    assert err.value == err.circular_mean


def test_relative_phase_error_identical_and_vectorised() -> None:
    x = smooth_noise(np.random.default_rng(7), (4, N))
    err = m.relative_phase_error(x, x)
    assert isinstance(err.circular_mean, np.ndarray) and err.circular_mean.shape == (4,)
    assert np.allclose(err.circular_mean, 0.0) and np.allclose(err.plain_mean, 0.0)


def test_relative_phase_error_circular_vs_plain_across_pi() -> None:
    p = np.linspace(0, 40 * np.pi, N)
    err = m.relative_phase_error_from_phases(p + np.pi + 0.3 * np.sin(p), p)
    assert abs(err.circular_mean) == pytest.approx(np.pi, abs=1e-3)
    assert abs(err.plain_mean) < 1.0


# --------------------------------------------------------------------------- synchronisation


def test_group_synchronization_identical_and_offsets() -> None:
    base = W * T
    rho_t, rho = m.group_synchronization(np.stack([base] * 4))
    assert rho == pytest.approx(1.0) and np.allclose(rho_t, 1.0)
    rho_t, rho = m.group_synchronization(np.stack([base, base + 0.4, base - 2.0, base + 3.0]))
    assert rho == pytest.approx(1.0) and rho_t.shape == (N,)


def test_group_synchronization_known_value() -> None:
    # two players +-delta/2 around the group phase, switching sides: rho(t) = cos(delta / 2)
    delta = 0.8
    s = np.where((np.arange(N) // 50) % 2 == 0, 1.0, -1.0)
    base = W * T
    _, rho = m.group_synchronization(np.stack([base + delta * s / 2, base - delta * s / 2]))
    assert rho == pytest.approx(np.cos(delta / 2), abs=1e-3)


def test_group_synchronization_independent_phases() -> None:
    rng = np.random.default_rng(8)
    # independent random walks around different frequencies: E|mean of 4 unit vectors|
    # is about sqrt(pi / (4 P)) = 0.44
    freq = 2 * np.pi * rng.uniform(0.1, 0.4, size=(20, 4, 1))
    walk = np.cumsum(rng.normal(0, 0.3, size=(20, 4, N)), axis=-1)
    _, rho = m.group_synchronization(freq * T + walk)
    assert isinstance(rho, np.ndarray) and rho.shape == (20,)
    assert 0.3 < rho.mean() < 0.6
    assert np.all(rho < 0.8)


def test_group_synchronization_leading_axes_and_errors() -> None:
    rng = np.random.default_rng(9)
    ph = rng.uniform(0, 2 * np.pi, size=(2, 3, 4, 60))
    rho_t, rho = m.group_synchronization(ph)
    assert rho_t.shape == (2, 3, 60) and np.shape(rho) == (2, 3)
    _, single = m.group_synchronization(ph[1, 2])
    assert rho[1, 2] == pytest.approx(single)
    with pytest.raises(ValueError, match="at least 2 players"):
        m.group_synchronization(ph[..., :1, :])
    with pytest.raises(ValueError, match="n_players"):
        m.group_synchronization(ph[0, 0, 0])


def test_group_synchronization_from_positions() -> None:
    pos = np.stack([0.1 * np.sin(W * T + d) for d in (0.0, 0.5, 1.0, -0.4)])
    _, rho = m.group_synchronization_from_positions(pos)
    assert rho == pytest.approx(1.0, abs=1e-3)
    noise = smooth_noise(np.random.default_rng(10), (4, N))
    _, rho_noise = m.group_synchronization_from_positions(noise)
    assert rho_noise < 0.8


def test_dyadic_synchronization() -> None:
    p = W * T
    assert m.dyadic_synchronization(p + 1.3, p) == pytest.approx(1.0)
    s = np.where(np.arange(N) % 2 == 0, 1.0, -1.0)
    assert m.dyadic_synchronization(p + 0.5 * s, p) == pytest.approx(np.cos(0.5))
    rng = np.random.default_rng(11)
    a, b = m.phase(smooth_noise(rng, (2, N)))
    assert m.dyadic_synchronization(a, b) < 0.5


# --------------------------------------------------------------------------- kinematics


def test_velocity_emd() -> None:
    rng = np.random.default_rng(12)
    v = rng.normal(0, 0.3, size=(3, N))
    assert np.allclose(m.velocity_emd(v, v), 0.0)
    assert np.allclose(m.velocity_emd(v, v + 0.1), 0.1)
    u = rng.normal(0.05, 0.25, size=(3, 1500))  # different sample counts
    out = m.velocity_emd(v, u)
    for i in range(3):
        assert out[i] == pytest.approx(wasserstein_distance(v[i], u[i]))
    same = m.velocity_emd(v, rng.normal(0.05, 0.25, size=(3, N)))
    for i in range(3):
        assert same[i] > 0
    hist = m.velocity_emd(v[0], u[0], bins=200)
    assert hist == pytest.approx(out[0], abs=0.01)
    edges = np.linspace(-2, 2, 81)
    assert m.velocity_emd(v[0], v[0], bins=edges) == 0.0
    with pytest.raises(ValueError, match="leading shape"):
        m.velocity_emd(v, u[:2])


def test_motion_is_degenerate() -> None:
    moving = 0.1 * np.sin(W * T)
    flags = m.motion_is_degenerate(np.stack([moving, 1e-4 * moving, np.zeros(N)]))
    assert flags.tolist() == [False, True, True]
    slow = 0.1 * np.sin(2 * np.pi * 0.02 * T)  # 1.2 cycles in 60 s
    assert m.motion_is_degenerate(slow)
    assert not m.motion_is_degenerate(slow, min_cycles=1.0)


# --------------------------------------------------------------------------- all at once


def _group(rng: np.random.Generator, trials: int) -> dict[str, np.ndarray]:
    pos = smooth_noise(rng, (trials, 1, N))
    # a common motion plus individual noise: a moderately synchronised group of five
    group = 0.8 * pos + 0.4 * smooth_noise(rng, (trials, 5, N))
    vel = np.gradient(group, DT, axis=-1)
    return {"pos": group, "vel": vel}


def test_trial_metrics_consistent_with_functions() -> None:
    rng = np.random.default_rng(13)
    g = _group(rng, 3)
    pos, vel = g["pos"], g["vel"]
    ref = pos[:, 1:3].mean(axis=1)
    res = m.trial_metrics(pos[:, 0], vel[:, 0], ref, pos[:, 1:4], vel[:, 4])
    xc = m.cross_covariance(ref, pos[:, 0])
    assert np.allclose(res.time_lag_s, xc.lag_s) and np.allclose(res.max_cross_covariance, xc.K)
    assert np.allclose(res.rms_error, m.rms_error(pos[:, 0], ref))
    rpe = m.relative_phase_error(ref, pos[:, 0])
    assert np.allclose(res.relative_phase_error, rpe.circular_mean)
    assert np.allclose(res.relative_phase_error_plain, rpe.plain_mean)
    _, rho = m.group_synchronization_from_positions(pos[:, :4])
    assert np.allclose(res.group_synchronization, rho)
    ph = m.phase(np.stack([ref, pos[:, 0]]))
    assert np.allclose(res.dyadic_synchronization, m.dyadic_synchronization(ph[0], ph[1]))
    assert np.allclose(res.velocity_emd, m.velocity_emd(vel[:, 0], vel[:, 4]))
    assert res.degenerate.tolist() == [False] * 3
    one = m.trial_metrics(pos[1, 0], vel[1, 0], ref[1], pos[1, 1:4], vel[1, 4])
    assert one.group_synchronization == pytest.approx(res.group_synchronization[1])
    assert isinstance(one.degenerate, bool | np.bool_)


def test_trial_metrics_shape_errors() -> None:
    x = np.zeros((2, N)) + np.sin(W * T)
    with pytest.raises(ValueError, match="other_positions"):
        m.trial_metrics(x, x, x, np.zeros((2, 3, N - 1)), x)
    with pytest.raises(ValueError, match="shape"):
        m.trial_metrics(x, x, x[:1], np.zeros((2, 3, N)), x)


# Speed: benchmarks/bench_validate.py (make bench), not a timed unit test.


# --------------------------------------------------------------------------- bad input


def test_mismatched_shapes() -> None:
    a, b = np.zeros(300), np.zeros(299)
    for fn in (m.rms_error, m.cross_covariance, m.relative_phase_error, m.dyadic_synchronization):
        with pytest.raises(ValueError, match="shape"):
            fn(a, b)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_rejected(bad: float) -> None:
    x = np.sin(W * T)
    y = x.copy()
    y[7] = bad
    calls = [
        lambda: m.rms_error(y, x),
        lambda: m.cross_covariance(x, y),
        lambda: m.hilbert_protophase(y),
        lambda: m.protophase_to_phase(y),
        lambda: m.relative_phase_error(x, y),
        lambda: m.group_synchronization(np.stack([x, y])),
        lambda: m.dyadic_synchronization(x, y),
        lambda: m.velocity_emd(x, y),
        lambda: m.motion_is_degenerate(y),
    ]
    for call in calls:
        with pytest.raises(CyberplayerError, match="non-finite"):
            call()


def test_scalar_and_non_numeric_rejected() -> None:
    with pytest.raises(ValueError, match="time axis"):
        m.rms_error(1.0, 1.0)
    with pytest.raises(ValueError, match="numeric"):
        m.phase(["a", "b", "c"])


def _wandering(rng, n_players, n=2010):
    # Independent players: own start phase, own mean frequency (0.2-0.5 Hz), wandering.
    f = rng.uniform(0.2, 0.5, (n_players, 1)) + 0.2 * rng.standard_normal((n_players, n))
    return rng.uniform(0, 2 * np.pi, (n_players, 1)) + np.cumsum(2 * np.pi * 0.03 * f, axis=-1)


def test_group_sync_surrogates_give_the_chance_level_of_independent_players():
    from cyberplayer.analysis.metrics import group_synchronization, group_synchronization_surrogates

    rng = np.random.default_rng(3)
    excess = []
    for _ in range(20):
        th = _wandering(rng, 4)
        mean, _ = group_synchronization_surrogates(th, rng, n_surrogates=10)
        excess.append(group_synchronization(th)[1] - mean)
    # Independent players are at chance: the excess over the surrogates is near zero.
    assert abs(np.mean(excess)) < 0.03
    # The chance level falls with the group size (the bias the surrogates remove).
    small, _ = group_synchronization_surrogates(_wandering(rng, 4), rng)
    large, _ = group_synchronization_surrogates(_wandering(rng, 16), rng)
    assert large < small - 0.1
    # Batched over trials, reproducible from the generator.
    th = np.stack([_wandering(rng, 5) for _ in range(3)])
    a = group_synchronization_surrogates(th, np.random.default_rng(1))
    b = group_synchronization_surrogates(th, np.random.default_rng(1))
    assert a[0].shape == (3,) and np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    with pytest.raises(CyberplayerError, match="n_surrogates"):
        group_synchronization_surrogates(th, rng, n_surrogates=0)
