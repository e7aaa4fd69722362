"""Two cyber players learning together in one group, then validated side by side.

The PettingZoo environment :class:`cyberplayer.envs.pettingzoo.MirrorGameParallelEnv`
seats two agents in the training group (VT1..VT4) in closed loop: seats 2 and 3 (VT3's
and VT4's) are played by the agents, which see each other when the graph joins them;
VT1 and VT2 play their seats with the optimal-control law. Each agent is rewarded for
moving like its seat's VT (a shadow copy, paper Eq. 1). Each learns with its own deep-Q
learner from this package (:class:`cyberplayer.learn.numpy_learner.FastQLearner`, the
paper's network with the ``default`` preset's Adam, Huber loss and double DQN, one
update per step from its own replay buffer), exploring epsilon-greedily with epsilon
multiplied by 0.9 after every trial down to 0.1 (independent learners: each treats the
other as part of its environment).

Validation plays unseen trials greedily and reports, per agent: the mean reward per
step, the RMS distance to its reference VT and the paper's RMS gap (mean over the seat's
neighbours of ``RMS(agent, neighbour) - RMS(reference, neighbour)``; 0 means as close to
the neighbours as the VT it replaces), each beside a random policy on the same trials.

Run (about a minute)::

    python examples/two_cps.py                  # 40 trials of 15 s, 10 validation trials
    python examples/two_cps.py --trials 2 --validation-trials 1 --duration 1   # a smoke run
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cyberplayer.core.constants import n_steps
from cyberplayer.envs.pettingzoo import MirrorGameParallelEnv
from cyberplayer.learn.dqn import input_scaling, trial_seed
from cyberplayer.learn.numpy_learner import FastQLearner
from cyberplayer.learn.qnet import init_params, layer_sizes
from cyberplayer.learn.replay import ReplayBuffer
from cyberplayer.policy import ACTIONS


@dataclass(frozen=True)
class Args:
    """Options of the run."""

    trials: int = 40
    """Training trials (episodes)."""
    validation_trials: int = 10
    """Unseen trials played greedily after training."""
    duration: float = 15.0
    """Trial length, s."""
    seats: tuple[int, ...] = (2, 3)
    """Seats played by the learning agents (the others are VTs)."""
    seed: int = 0
    """Root seed: networks, exploration, replay sampling and trials."""
    lr: float = 1e-3
    """Adam learning rate (the ``default`` preset's 1e-4 needs hundreds of trials)."""
    learning_starts: int = 500
    """Transitions stored before the first update."""


class Learner:
    """One agent's Q-network, replay buffer and exploration generator."""

    def __init__(self, n_inputs: int, args: Args, ss: np.random.SeedSequence) -> None:
        init_ss, rng_ss = ss.spawn(2)
        sizes = layer_sizes(n_inputs, len(ACTIONS))
        scaling = input_scaling("physical", n_inputs // 4)
        self.q = FastQLearner(
            sizes,
            init_params(sizes, np.random.default_rng(init_ss)),
            gamma=0.95,
            lr=args.lr,
            optimizer="adam",
            loss="huber",
            double_dqn=True,
            in_offset=scaling.xoffset,
            in_gain=scaling.gain,
            in_ymin=scaling.ymin,
        )
        self.buffer = ReplayBuffer(200_000, n_inputs)
        self.rng = np.random.default_rng(rng_ss)

    def act(self, obs: np.ndarray, epsilon: float) -> int:
        """Epsilon-greedy action index."""
        if self.rng.random() < epsilon:
            return int(self.rng.integers(len(ACTIONS)))
        return int(np.argmax(self.q.q_values(obs[None])[0]))

    def learn(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        learning_starts: int,
    ) -> None:
        """Store the transition; one batch-32 update; the target network every 150 updates."""
        self.buffer.add(obs, action, reward, next_obs)
        if len(self.buffer) >= learning_starts:
            b = self.buffer.sample(32, self.rng)
            self.q.update(b.obs, b.action, b.reward, b.next_obs, b.bootstrap)
            if self.q.steps % 150 == 0:
                self.q.sync_target()


def rms(a: np.ndarray, b: np.ndarray) -> float:
    """Root-mean-square distance of two position series."""
    return float(np.sqrt(np.mean((a - b) ** 2)))


def play(
    env: MirrorGameParallelEnv,
    seed: int,
    choose: dict[str, Callable[[np.ndarray], int]],
    learners: dict[str, Learner] | None = None,
    learning_starts: int = 0,
) -> dict[str, dict[str, float]]:
    """One trial; ``choose[agent](obs) -> action``. With ``learners``, store and learn."""
    obs, infos = env.reset(seed=seed)
    agents = list(env.agents)
    n = len(infos[agents[0]]["graph"])
    x = {a: [0.0] for a in agents}
    ref = {a: [0.0] for a in agents}
    seats = [[0.0] * n]
    rewards = dict.fromkeys(agents, 0.0)
    steps = 0
    while env.agents:
        actions = {a: choose[a](obs[a]) for a in agents}
        next_obs, reward, _, _, infos = env.step(actions)
        steps += 1
        for a in agents:
            rewards[a] += reward[a]
            x[a].append(infos[a]["cp_position"])
            ref[a].append(infos[a]["target_position"])
            if learners is not None:
                learners[a].learn(obs[a], actions[a], reward[a], next_obs[a], learning_starts)
        seats.append(env.state()[:n].tolist())
        obs = next_obs
    xs = np.array(seats)
    out = {}
    for a in agents:
        cp, vt = np.array(x[a]), np.array(ref[a])
        nbs = infos[a]["neighbours"]
        gap = np.mean([rms(cp, xs[:, j]) - rms(vt, xs[:, j]) for j in nbs])
        out[a] = {
            "reward": rewards[a] / steps,
            "rms_to_reference": rms(cp, vt),
            "rms_gap": float(gap),
        }
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, dict[str, float]]:
    """Train, validate, print the per-agent table; returns it (agent -> figure -> value)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=Args.trials)
    ap.add_argument("--validation-trials", type=int, default=Args.validation_trials)
    ap.add_argument("--duration", type=float, default=Args.duration)
    ap.add_argument("--seats", type=int, nargs="+", default=list(Args.seats))
    ap.add_argument("--seed", type=int, default=Args.seed)
    ns = ap.parse_args(argv)
    args = Args(ns.trials, ns.validation_trials, ns.duration, tuple(ns.seats), ns.seed)
    env = MirrorGameParallelEnv(controlled=args.seats, duration_s=args.duration)
    n_inputs = env.observation_space(env.possible_agents[0]).shape[0]  # type: ignore[index]
    children = np.random.SeedSequence(args.seed).spawn(len(env.possible_agents) + 1)
    pairs = zip(env.possible_agents, children[:-1], strict=True)
    learners = {a: Learner(n_inputs, args, ss) for a, ss in pairs}
    t0 = time.perf_counter()
    epsilon = 1.0
    for trial in range(args.trials):
        explore = {a: (lambda o, lr=lr, e=epsilon: lr.act(o, e)) for a, lr in learners.items()}
        play(env, trial_seed(args.seed, trial), explore, learners, args.learning_starts)
        epsilon = max(0.1, epsilon * 0.9)
    train_s = time.perf_counter() - t0
    greedy = {a: (lambda o, lr=lr: lr.act(o, 0.0)) for a, lr in learners.items()}
    rng = np.random.default_rng(children[-1])
    uniform = dict.fromkeys(learners, lambda o: int(rng.integers(len(ACTIONS))))
    runs: dict[str, list[dict[str, dict[str, float]]]] = {"cp": [], "random": []}
    for k in range(args.validation_trials):
        seed = trial_seed(args.seed, 1_000_000 + k)  # never a training trial's seed
        runs["cp"].append(play(env, seed, greedy))
        runs["random"].append(play(env, seed, uniform))
    table = {
        a: {
            f"{name}_{who}": float(np.mean([r[a][name] for r in runs[who]]))
            for who in ("cp", "random")
            for name in ("reward", "rms_to_reference", "rms_gap")
        }
        for a in env.possible_agents
    }
    steps = args.trials * (n_steps(args.duration) - 1)
    print(
        f"trained {len(learners)} agents for {args.trials} trials ({steps} steps each) in "
        f"{train_s:.1f} s; validation over {args.validation_trials} unseen trials:"
    )
    print(f"{'agent':10} {'reward':>18} {'RMS to reference':>18} {'RMS gap':>18}")
    print(f"{'':10} {'CP / random':>18} {'CP / random':>18} {'CP / random':>18}")
    for a, row in table.items():
        cells = [
            f"{row[f'{m}_cp']:.4f} / {row[f'{m}_random']:.4f}"
            for m in ("reward", "rms_to_reference", "rms_gap")
        ]
        print(f"{a:10} " + " ".join(f"{c:>18}" for c in cells))
    return table


if __name__ == "__main__":
    main()
