"""HKB oscillator (paper Eq. 3): known behaviour of the equation and of the integrator."""

import numpy as np
import pytest

from cyberplayer.game import hkb


def _run(x, v, steps, dt, **p):
    xs = np.empty(steps)
    for k in range(steps):
        x, v = hkb.rk4_step(x, v, 0.0, dt=dt, **p)
        xs[k] = x
    return xs, v


@pytest.mark.parametrize("x0", [0.05, 2.0])
def test_limit_cycle_is_reached_from_inside_and_outside(x0):
    # gamma > 0: energy is pumped in at small amplitude and removed at large amplitude,
    # so the oscillator settles on one cycle whatever the start (Haken et al. 1985).
    p = {"omega": 1.0, "alpha": 1.0, "beta": 1.0, "gamma": 1.0}
    xs, _ = _run(x0, 0.0, 6000, 0.01, **p)
    amp = np.abs(xs[-1000:]).max()
    # First-harmonic balance predicts A = 1 for these parameters; the exact cycle of
    # this weakly nonlinear oscillator is within a few percent of it.
    assert amp == pytest.approx(hkb.limit_cycle_amplitude(**p), rel=0.05)


def test_limit_cycle_period_close_to_natural_frequency():
    p = {"omega": 2.0, "alpha": 0.1, "beta": 0.1, "gamma": 0.1}
    xs, _ = _run(0.5, 0.0, 20000, 0.005, **p)
    tail = xs[-8000:]
    crossings = np.flatnonzero((tail[:-1] < 0) & (tail[1:] >= 0))
    period = np.diff(crossings).mean() * 0.005
    assert period == pytest.approx(2 * np.pi / 2.0, rel=0.02)


def test_paper_parameters_are_dissipative():
    # docs/original.md: gamma = -1, so (x^2 + 2 v^2 + 1) v always removes energy.
    xs, v = _run(0.4, 0.0, 3000, 0.03, omega=0.75)
    assert abs(xs[-1]) < 1e-6 and abs(v) < 1e-6


def test_rk4_is_fourth_order():
    p = {"omega": 1.3, "alpha": 1.0, "beta": 2.0, "gamma": -1.0}
    ref_x, _ = _run(0.3, 0.5, 4096, 1.0 / 4096, **p)
    errs = []
    for n in (32, 64):
        xs, _ = _run(0.3, 0.5, n, 1.0 / n, **p)
        errs.append(abs(xs[-1] - ref_x[-1]))
    assert errs[0] / errs[1] == pytest.approx(16.0, rel=0.2)


def test_vectorised_over_agents_and_trials():
    x = np.zeros((3, 4))
    v = np.linspace(-1, 1, 12).reshape(3, 4)
    omega = np.array([0.4, 0.5, 0.75, 1.0])
    xb, vb = hkb.rk4_step(x, v, 1.0, omega=omega)
    for i in range(3):
        for j in range(4):
            xs, vs = hkb.rk4_step(0.0, v[i, j], 1.0, omega=omega[j])
            assert xb[i, j] == pytest.approx(float(xs)) and vb[i, j] == pytest.approx(float(vs))


def test_clip_keeps_track():
    np.testing.assert_array_equal(hkb.clip_to_track([-0.7, 0.1, 0.6]), [-0.5, 0.1, 0.5])


def test_limit_cycle_amplitude_needs_positive_gamma():
    with pytest.raises(ValueError, match="gamma > 0"):
        hkb.limit_cycle_amplitude(1.0, 1.0, 2.0, -1.0)
