"""The DQN update of :class:`~cyberplayer.learn.numpy_learner.FastQLearner` as one
compiled call.

:class:`FastQLearner` does an update in about 70 NumPy operations on tiny arrays, each
with a few microseconds of fixed cost; here the same arithmetic (target forward pass, TD
target, online forward pass, loss gradient, back-propagation, optimiser step) runs in one
Numba function, the matrix products still by BLAS (``np.dot`` on float32). The results
equal the NumPy kernel's to float32 rounding (tests: 1e-5 on the same batches, and the
gradients against ``torch.autograd``); ``benchmarks/bench_dqn.py`` measures the speed.

The parameters stay in :class:`FastQLearner`'s flat float32 buffers, so checkpoints,
target syncs and inference are unchanged; only :meth:`FastQLearner.update` is routed here
(``kernel="fused"``, the default).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numba
import numpy as np
from numpy.typing import NDArray

from cyberplayer.learn.fast_random import lemire_fill

#: Loss and optimiser codes of the kernel (the order of numpy_learner.LOSSES / OPTIMIZERS).
LOSS_CODES = {"mse": 0, "huber": 1, "mse_all": 2}
OPTIMIZER_CODES = {"sgd": 0, "adam": 1}


def layout(sizes: Sequence[int]) -> NDArray[np.int64]:
    """Per layer ``k``: (weight offset, bias offset, inputs, outputs) in the flat buffer
    (the order of :class:`~cyberplayer.learn.numpy_learner.FlatParams`: W1, b1, W2, ...)."""
    rows, off = [], 0
    for n_in, n_out in itertools.pairwise(sizes):
        rows.append((off, off + n_in * n_out, n_in, n_out))
        off += n_in * n_out + n_out
    return np.array(rows, dtype=np.int64)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _tanh(x):
    """float32 tanh as a rational function (the minimax approximation Eigen uses, within
    4e-7 of the exact value): Numba's own ``np.tanh`` on float32 calls libm element by
    element, 20x slower than NumPy's, which made it most of an update (measured)."""
    f = np.float32
    x = min(max(x, f(-7.90531110763549805)), f(7.90531110763549805))
    x2 = x * x
    p = x2 * f(-2.76076847742355e-16) + f(2.00018790482477e-13)
    p = x2 * p + f(-8.60467152213735e-11)
    p = x2 * p + f(5.12229709037114e-08)
    p = x2 * p + f(1.48572235717979e-05)
    p = x2 * p + f(6.37261928875436e-04)
    p = x2 * p + f(4.89352455891786e-03)
    q = x2 * f(1.19825839466702e-06) + f(1.18534705686654e-04)
    q = x2 * q + f(2.26843463243900e-03)
    q = x2 * q + f(4.89352518554385e-03)
    return x * p / q


@numba.njit(cache=True, error_model="numpy")
def _scaled_T(obs, idx, in_offset, in_gain, in_ymin, zT, col0):
    """Write the scaled inputs ``(obs[idx] - in_offset) * in_gain + in_ymin`` transposed
    into columns ``col0 ..`` of ``zT`` (n_in, columns): the layout the forward pass
    multiplies (float32, the same three operations as the NumPy expression)."""
    for c in range(zT.shape[0]):
        off, gain = in_offset[c], in_gain[c]
        for i in range(idx.size):
            zT[c, col0 + i] = (obs[idx[i], c] - off) * gain + in_ymin


@numba.njit(cache=True, error_model="numpy")
def _forward(flat, lay, hT, acts, keep):
    """Output (B, n_out) of the network for the scaled inputs ``hT`` (n_in, B); with
    ``keep`` the hidden activations are written to ``acts`` (flat, layer after layer, each
    (B, width) row-major).

    Computed transposed, ``W h^T`` with both operands C-contiguous: Numba's ``np.dot`` with
    a transposed operand was 1.7x slower on these shapes (measured). The bias and tanh run
    over contiguous rows, so that they vectorise."""
    B = hT.shape[1]
    h = hT
    pos = 0
    n_layers = lay.shape[0]
    for k in range(n_layers):
        w0, b0, n_in, n_out = lay[k, 0], lay[k, 1], lay[k, 2], lay[k, 3]
        W = flat[w0 : w0 + n_in * n_out].reshape(n_out, n_in)
        out = np.dot(W, h)
        hidden = k < n_layers - 1
        for j in range(n_out):
            bj = flat[b0 + j]
            row = out[j]
            if hidden:
                for i in range(B):
                    row[i] = _tanh(row[i] + bj)
            else:
                for i in range(B):
                    row[i] = row[i] + bj
        if hidden and keep:
            for i in range(B):
                base = pos + i * n_out
                for j in range(n_out):
                    acts[base + j] = out[j, i]
            pos += B * n_out
        h = out
    return np.ascontiguousarray(h.T)


@numba.njit(cache=True, error_model="numpy")
def _td_targets(q_next, q_sel, reward, bootstrap, gamma, double_dqn):
    """``r + gamma * bootstrap * max_a Q_target(x', a)``; double DQN evaluates the target
    network at the online network's argmax ``q_sel``."""
    B = q_next.shape[0]
    y = np.empty(B, np.float32)
    for i in range(B):
        best = q_next[i, 0]
        if double_dqn:
            best = q_next[i, np.argmax(q_sel[i])]
        else:
            for j in range(1, q_next.shape[1]):
                best = max(best, q_next[i, j])
        y[i] = reward[i] + np.float32(gamma) * bootstrap[i] * best
    return y


@numba.njit(cache=True, error_model="numpy")
def _backprop(online, grad, lay, z, acts, g, stored):
    """Fill ``grad`` from the loss gradient ``g`` at the outputs: W_k's gradient is
    ``g^T h_(k-1)``, b_k's the sum of ``g`` over the batch. ``acts`` holds ``stored`` rows
    per layer, of which the batch is the first."""
    f32 = np.float32
    B = z.shape[0]
    n_layers = lay.shape[0]
    ends = np.zeros(n_layers, np.int64)  # where each hidden layer's batch rows end in acts
    pos = 0
    for k in range(n_layers - 1):
        ends[k] = pos + B * lay[k, 3]
        pos += stored * lay[k, 3]
    for k in range(n_layers - 1, -1, -1):
        w0, b0, n_in, width = lay[k, 0], lay[k, 1], lay[k, 2], lay[k, 3]
        if k == 0:
            h_prev = z
        else:
            h_prev = acts[ends[k - 1] - B * n_in : ends[k - 1]].reshape(B, n_in)
        grad[w0 : w0 + n_in * width] = np.dot(g.T, h_prev).reshape(-1)
        for j in range(width):
            s = f32(0.0)
            for i in range(B):
                s += g[i, j]
            grad[b0 + j] = s
        if k > 0:
            W = online[w0 : w0 + n_in * width].reshape(width, n_in)
            g = np.dot(g, W)
            for i in range(B):
                for j in range(n_in):
                    g[i, j] *= f32(1.0) - h_prev[i, j] * h_prev[i, j]


@numba.njit(cache=True, error_model="numpy")
def _optimiser_step(online, grad, m, v, lr, momentum, b1, b2, eps, steps, opt_code):
    """SGD (with momentum) or Adam on the flat buffer, as FastQLearner.apply_gradient."""
    f32 = np.float32
    if opt_code == 0:
        for p in range(online.size):
            if momentum:
                m[p] = f32(momentum) * m[p] + grad[p]
                online[p] -= f32(lr) * m[p]
            else:
                online[p] -= f32(lr) * grad[p]
        return
    c1 = 1.0 - b1**steps
    c2 = 1.0 - b2**steps
    for p in range(online.size):
        m[p] = f32(b1) * m[p] + f32(1.0 - b1) * grad[p]
        v[p] = f32(b2) * v[p] + f32(1.0 - b2) * (grad[p] * grad[p])
        denom = np.sqrt(v[p] / f32(c2)) + f32(eps)
        online[p] -= f32(lr / c1) * (m[p] / denom)


@numba.njit(cache=True, error_model="numpy")
def fused_update(
    online,
    target,
    grad,
    m,
    v,
    lay,
    obs,
    action,
    reward,
    next_obs,
    bootstrap,
    in_offset,
    in_gain,
    in_ymin,
    out_offset,
    out_gain,
    out_ymin,
    gamma,
    lr,
    momentum,
    b1,
    b2,
    eps,
    steps,
    loss_code,
    opt_code,
    double_dqn,
    acts,
):
    """One DQN update (paper Eq. 2), in place on the flat float32 buffers ``online``,
    ``grad``, ``m`` and ``v``; ``steps`` is the optimiser step after this one. Returns
    (loss, max |Q| of the batch), as :meth:`FastQLearner.update`."""
    return fused_update_from(
        online,
        target,
        grad,
        m,
        v,
        lay,
        obs,
        action,
        reward,
        next_obs,
        bootstrap,
        np.arange(obs.shape[0]),
        in_offset,
        in_gain,
        in_ymin,
        out_offset,
        out_gain,
        out_ymin,
        gamma,
        lr,
        momentum,
        b1,
        b2,
        eps,
        steps,
        loss_code,
        opt_code,
        double_dqn,
        acts,
    )


@numba.njit(cache=True, error_model="numpy")
def fused_update_from(
    online,
    target,
    grad,
    m,
    v,
    lay,
    buf_obs,
    buf_action,
    buf_reward,
    buf_next,
    buf_boot,
    idx,
    in_offset,
    in_gain,
    in_ymin,
    out_offset,
    out_gain,
    out_ymin,
    gamma,
    lr,
    momentum,
    b1,
    b2,
    eps,
    steps,
    loss_code,
    opt_code,
    double_dqn,
    acts,
):
    """:func:`fused_update` on the replay rows ``idx`` (the mini-batch gathered here)."""
    B = idx.size
    n_in, n_out = lay[0, 2], lay[-1, 3]
    f32 = np.float32
    z_nextT = np.empty((n_in, B), np.float32)
    _scaled_T(buf_next, idx, in_offset, in_gain, in_ymin, z_nextT, 0)
    q_next = (_forward(target, lay, z_nextT, acts, False) - out_ymin) / out_gain + out_offset
    # Online forward pass, keeping the activations (double DQN: the next states in the
    # same products, their rows after the batch's); the error on the output scale.
    stored = 2 * B if double_dqn else B
    zT = np.empty((n_in, stored), np.float32)
    _scaled_T(buf_obs, idx, in_offset, in_gain, in_ymin, zT, 0)
    if double_dqn:
        zT[:, B:] = z_nextT
    o_all = _forward(online, lay, zT, acts, True)
    o = np.ascontiguousarray(o_all[:B])
    q_sel = (o_all[B:] - out_ymin) / out_gain + out_offset if double_dqn else q_next
    y = _td_targets(q_next, q_sel, buf_reward[idx], buf_boot[idx], gamma, double_dqn)
    g = np.zeros_like(o)
    loss = 0.0
    max_q = 0.0
    n_all = B * n_out
    for i in range(B):
        a = buf_action[idx[i]]
        err = o[i, a] - ((y[i] - out_offset[a]) * out_gain[a] + out_ymin)
        if loss_code == 1:  # huber, delta 1
            ae = abs(err)
            loss += 0.5 * err * err if ae < 1.0 else ae - 0.5
            g[i, a] = min(max(err, f32(-1.0)), f32(1.0)) / f32(B)
        elif loss_code == 0:  # mse
            loss += err * err
            g[i, a] = err * f32(2.0 / B)
        else:  # mse_all
            loss += err * err
            g[i, a] = err * f32(2.0 / n_all)
        for j in range(n_out):
            max_q = max(max_q, abs((o[i, j] - out_ymin) / out_gain[j] + out_offset[j]))
    loss = loss / n_all if loss_code == 2 else loss / B
    _backprop(online, grad, lay, np.ascontiguousarray(zT[:, :B].T), acts, g, stored)
    _optimiser_step(online, grad, m, v, lr, momentum, b1, b2, eps, steps, opt_code)
    return loss, max_q


@numba.njit(cache=True, error_model="numpy")
def greedy_action(
    flat, lay, obs, in_offset, in_gain, in_ymin, out_offset, out_gain, out_ymin, acts
):
    """The action of largest Q-value for one observation (the first of ties)."""
    zT = ((obs - in_offset) * in_gain + in_ymin).astype(np.float32).reshape(-1, 1)
    q = (_forward(flat, lay, zT, acts, False)[0] - out_ymin) / out_gain + out_offset
    return np.argmax(q)


@numba.njit(cache=True, error_model="numpy")
def replay_step(
    online,
    target,
    grad,
    m,
    v,
    lay,
    buf_obs,
    buf_action,
    buf_reward,
    buf_next,
    buf_boot,
    pos,
    size,
    obs,
    action,
    reward,
    next_obs,
    learn_from,
    idx,
    draw,
    next_uint32,
    rng_state,
    in_offset,
    in_gain,
    in_ymin,
    out_offset,
    out_gain,
    out_ymin,
    gamma,
    lr,
    momentum,
    b1,
    b2,
    eps,
    steps,
    loss_code,
    opt_code,
    double_dqn,
    acts,
):
    """One training step after the game's: store the transition at row ``pos`` of the
    replay buffer (holding ``size`` rows before it); once it holds ``learn_from`` rows,
    run :func:`fused_update_from` on the mini-batch rows ``idx``: with ``draw``, drawn here
    into ``idx`` from the generator state ``rng_state`` (as
    :func:`cyberplayer.learn.fast_random.uniform_indices`), else drawn by the caller; then
    the greedy action for ``next_obs`` with the updated network.

    The same operations, in the same order, as ``ReplayBuffer.add``,
    ``ReplayBuffer.indices``, ``FastQLearner.update_from`` and ``FastQLearner.greedy_action``
    called one after the other. Returns (updated, loss, max |Q|, greedy action)."""
    buf_obs[pos] = obs
    buf_next[pos] = next_obs
    buf_action[pos] = action
    buf_reward[pos] = reward
    buf_boot[pos] = 1.0
    size = min(size + 1, buf_obs.shape[0])
    updated = size >= learn_from
    loss, max_q = 0.0, 0.0
    if updated:
        if draw:
            lemire_fill(next_uint32, rng_state, size, idx)
        loss, max_q = fused_update_from(
            online,
            target,
            grad,
            m,
            v,
            lay,
            buf_obs,
            buf_action,
            buf_reward,
            buf_next,
            buf_boot,
            idx,
            in_offset,
            in_gain,
            in_ymin,
            out_offset,
            out_gain,
            out_ymin,
            gamma,
            lr,
            momentum,
            b1,
            b2,
            eps,
            steps,
            loss_code,
            opt_code,
            double_dqn,
            acts,
        )
    a = greedy_action(
        online,
        lay,
        buf_next[pos],
        in_offset,
        in_gain,
        in_ymin,
        out_offset,
        out_gain,
        out_ymin,
        acts,
    )
    return updated, loss, max_q, a
