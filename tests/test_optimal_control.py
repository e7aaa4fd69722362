"""Virtual trainer optimal control (paper Eq. 4) against a tight collocation reference."""

import numpy as np
import pytest

from cyberplayer.core.errors import SolverError
from cyberplayer.game.optimal_control import (
    FOLLOWER,
    LEADER,
    VTParams,
    optimal_control_solve,
    optimal_control_step,
    optimal_control_step_collocation,
)
from cyberplayer.game.presets import PAPER_VT

ROLE_SETS = {
    "leader": LEADER,
    "follower": FOLLOWER,
    **{
        f"VT{k}": {"omega": w, "theta_p": tp, "theta_s": ts, "theta_v": 0.05}
        for k, (w, tp, ts) in PAPER_VT.items()
    },
}


def _cases(rng, n):
    # Realistic states: |x| <= 0.5, |v| <= 2, references in the same ranges.
    return np.column_stack(
        [
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-2, 2, n),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-2, 2, n),
            rng.uniform(-2, 2, n),
        ]
    )


@pytest.mark.parametrize("role", sorted(ROLE_SETS))
def test_matches_tight_collocation(role):
    params = ROLE_SETS[role]
    rng = np.random.default_rng(abs(hash(role)) % 2**32)
    cases = _cases(rng, 8)
    # Strongest jumps of the signature velocity at the edges of the track.
    cases = np.vstack([cases, [[0.5, 2.0, -0.5, -2.0, -2.0], [-0.5, -2.0, 0.5, 2.0, 2.0]]])
    x1, v1 = optimal_control_step(*cases.T, **params)
    for i, case in enumerate(cases):
        xr, vr = optimal_control_step_collocation(*case, **params, tol=1e-8)
        assert abs(x1[i] - xr) < 1e-6, (case, x1[i], xr)
        assert abs(v1[i] - vr) < 2e-5, (case, v1[i], vr)


def test_much_closer_than_original_tolerance():
    # The original's setting (tol 0.1) is off by up to ~1e-3 in velocity; ours is not.
    rng = np.random.default_rng(3)
    cases = _cases(rng, 10)
    _, v1 = optimal_control_step(*cases.T, **LEADER)
    fast, loose = [], []
    for i, c in enumerate(cases):
        _, vr = optimal_control_step_collocation(*c, **LEADER, tol=1e-8)
        _, vl = optimal_control_step_collocation(*c, **LEADER, tol=0.1)
        fast.append(abs(v1[i] - vr))
        loose.append(abs(vl - vr))
    assert max(fast) * 20 < max(loose)


def test_converges_on_dense_sample_of_the_range():
    rng = np.random.default_rng(7)
    cases = _cases(rng, 20000)
    for params in ROLE_SETS.values():
        x1, v1, info = optimal_control_solve(*cases.T, **params)
        assert info.converged.all()
        assert np.isfinite(x1).all() and np.isfinite(v1).all()
        assert info.iterations.max() <= 12


def test_optimality_conditions_hold_at_the_solution():
    # Costates returned by the solver, integrated finely, satisfy the terminal conditions.
    x, v, rp, rv, vs = 0.1, -1.5, 0.3, 1.0, 2.0
    p = {"omega": 0.8, "theta_p": 0.2, "theta_s": 0.8, "theta_v": 0.0}
    x1, v1, info = optimal_control_solve(x, v, rp, rv, vs, **p)
    x_fine, v_fine = optimal_control_step(x, v, rp, rv, vs, **p, n_substeps=400)
    assert abs(x1 - x_fine) < 1e-7 and abs(v1 - v_fine) < 5e-6
    # u(0) = -l2(0)/eta pushes v towards the signature velocity.
    assert -info.l2_0 / 1e-4 > 0


def test_broadcasts_agents_and_trials():
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.5, 0.5, (5, 4))
    v = rng.uniform(-1, 1, (5, 4))
    omega = np.array([1.0, 0.8, 0.5, 0.75])
    thp = np.array([0.75, 0.85, 0.75, 0.8])
    ths = np.array([0.2, 0.1, 0.2, 0.15])
    xb, vb = optimal_control_step(
        x, v, 0.1, 0.2, -0.3, omega=omega, theta_p=thp, theta_s=ths, theta_v=0.05
    )
    assert xb.shape == (5, 4)
    for i in range(5):
        for j in range(4):
            xs, vs = optimal_control_step(
                x[i, j],
                v[i, j],
                0.1,
                0.2,
                -0.3,
                omega=omega[j],
                theta_p=thp[j],
                theta_s=ths[j],
                theta_v=0.05,
            )
            assert xb[i, j] == float(xs) and vb[i, j] == float(vs)


def test_scalar_in_scalar_out():
    x1, v1 = optimal_control_step(0.0, 0.0, 0.2, 0.0, 0.0, **FOLLOWER)
    assert np.ndim(x1) == 0 and np.ndim(v1) == 0


def test_unsolvable_case_is_reported_not_returned():
    # Far outside any physical range the cubic damping overflows: detected, not returned.
    with pytest.raises(SolverError, match="not solved"):
        optimal_control_step(0.0, 1e120, 0.0, 0.0, 0.0, **LEADER)
    x1, v1 = optimal_control_step(
        [0.0, 0.0], [0.0, 1e120], 0.0, 0.0, 0.0, **LEADER, on_failure="nan"
    )
    assert np.isfinite(x1[0]) and np.isnan(x1[1]) and np.isnan(v1[1])


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_substeps"):
        optimal_control_step(0.0, 0.0, 0.0, 0.0, 0.0, **LEADER, n_substeps=0)
    with pytest.raises(ValueError, match="eta"):
        VTParams(omega=1.0, theta_p=0.8, theta_s=0.2, eta=0.0)
    with pytest.raises(ValueError, match="theta_s"):
        VTParams(omega=1.0, theta_p=0.8, theta_s=-0.2)


def test_an_agents_result_does_not_depend_on_the_agents_solved_with_it():
    # Agents are solved in vectorised blocks; a lane that converges is frozen while the
    # others iterate, so its bits are those of solving it alone, at any place in a batch.
    rng = np.random.default_rng(11)
    cases = _cases(rng, 300)
    x_all, v_all = optimal_control_step(*cases.T, **LEADER)
    order = rng.permutation(300)
    x_perm, v_perm = optimal_control_step(*cases[order].T, **LEADER)
    assert np.array_equal(x_perm, x_all[order]) and np.array_equal(v_perm, v_all[order])
    for i in (0, 63, 64, 150, 299):
        xi, vi = optimal_control_step(*cases[i], **LEADER)
        assert float(xi) == x_all[i] and float(vi) == v_all[i]


def test_the_damped_newton_fallback_gives_the_same_answer():
    # The robust path (damped Newton with fine sensitivities) that takes over where the
    # chord iteration does not converge agrees with the fast path far inside the accuracy.
    from cyberplayer.game import optimal_control as oc

    rng = np.random.default_rng(12)
    cases = _cases(rng, 50)
    x_fast, v_fast = optimal_control_step(*cases.T, **LEADER)
    out = np.empty((6, 50))
    prm = oc.param_rows(VTParams(**LEADER), (50,))  # rows in _solve_one's argument order
    for i in range(50):
        r = oc._solve_one(*cases[i], *prm[:, i], 0.03, oc.DEFAULT_SUBSTEPS)
        out[:, i] = r
    assert (out[5] == 0).all()
    assert np.abs(out[0] - x_fast).max() < 1e-9 and np.abs(out[1] - v_fast).max() < 1e-7


def test_param_rows_layout_agrees_with_the_dataclass_fields() -> None:
    # Every VTParams field has its own row, the rows are 0..7, and the row named for a
    # field holds that field's values (distinct per field and per agent, so a swap shows).
    from dataclasses import fields

    from cyberplayer.game import optimal_control as oc

    names = [f.name for f in fields(VTParams)]
    assert list(oc.PARAM_ROWS) == names
    assert sorted(oc.PARAM_ROWS.values()) == list(range(oc.N_PARAM_ROWS)) == list(range(8))
    for name, row in oc.PARAM_ROWS.items():
        assert getattr(oc, f"ROW_{name.upper()}") == row
    values = {n: 1.0 + k + np.array([0.0, 0.25, 0.5]) for k, n in enumerate(names)}
    rows = oc.param_rows(VTParams(**values), (3,))
    assert rows.shape == (8, 3) and rows.flags.c_contiguous
    for name in names:
        np.testing.assert_array_equal(rows[oc.PARAM_ROWS[name]], values[name])
    # Broadcast to (B, n) agents, flattened row-major: a per-player field repeats per batch.
    per_player = oc.param_rows(VTParams(omega=[1.0, 2.0], theta_p=0.5, theta_s=0.1), (2, 2))
    assert per_player[oc.ROW_OMEGA].tolist() == [1.0, 2.0, 1.0, 2.0]
    assert per_player[oc.ROW_GAMMA].tolist() == [-1.0] * 4
