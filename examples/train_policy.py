"""Train a small policy in the Gymnasium environment, then benchmark it as a planner.

REINFORCE with a running-mean baseline: a two-layer torch network maps the flat observation to the
mean of a Gaussian over (v, w); the reward is CrowdNav's plus progress toward the goal. Training
stops after ``--minutes`` (or ``--episodes``); the deterministic policy (the Gaussian's mean) then
becomes a planner (``simcrowd.tooling.gym.policy.policy_planner``) and runs the benchmark suite beside the
shipped baselines (``simcrowd.tooling.benchmark.run_benchmark``, what ``simcrowd benchmark`` runs). A few
minutes of training teach little: the numbers are what they are, measured by the same code on the
same episodes as the baselines'.

    .venv/bin/python examples/train_policy.py --minutes 3 --suite quick --workers 2
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels; registers the envs

# isort: split
import argparse
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from simcrowd import register_planner
from simcrowd.tooling.benchmark import run_benchmark
from simcrowd.tooling.gym.env import CrowdNavReward
from simcrowd.tooling.gym.policy import file_digest, policy_planner


class Net(torch.nn.Module):
    """Flat observation -> the mean action in [-1, 1]^2 (scaled to the action box by the policy)."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.body = torch.nn.Sequential(torch.nn.Linear(n, 64), torch.nn.Tanh(), torch.nn.Linear(64, 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.body(x / 10.0))  # positions in metres: about unit scale


class Deterministic:
    """The trained policy for the planner: the mean action, scaled to the action box."""

    def __init__(self, net: Net, low: np.ndarray, high: np.ndarray) -> None:
        self.net, self.low, self.high = net, low, high

    def __call__(self, flat_obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            a = self.net(torch.as_tensor(flat_obs, dtype=torch.float32)).numpy()
        return self.low + (a + 1.0) / 2.0 * (self.high - self.low)


def train(scenario: str, minutes: float, max_episodes: int, seed: int) -> tuple[Net, dict[str, Any]]:
    torch.manual_seed(seed)
    env = gymnasium.wrappers.FlattenObservation(
        gymnasium.make(f"simcrowd/{scenario}-v0", reward=CrowdNavReward(progress=0.1), counterfactual=False)
    )
    n = int(np.prod(env.observation_space.shape or (0,)))
    box = env.action_space
    assert isinstance(box, gymnasium.spaces.Box)
    low, high = box.low.astype(np.float64), box.high.astype(np.float64)
    net = Net(n)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    std, baseline, returns = 0.3, 0.0, []
    t_end, episode = time.perf_counter() + 60.0 * minutes, 0
    while episode < max_episodes and (episode == 0 or time.perf_counter() < t_end):
        obs, _ = env.reset(seed=seed + episode)
        logps, rewards, done = [], [], False
        while not done:
            mean = net(torch.as_tensor(obs, dtype=torch.float32))
            dist = torch.distributions.Normal(mean, std)
            u = dist.sample()
            logps.append(dist.log_prob(u).sum())
            a = low + (u.clamp(-1, 1).numpy() + 1.0) / 2.0 * (high - low)
            obs, r, terminated, truncated, _ = env.step(a.astype(np.float32))
            rewards.append(float(r))
            done = terminated or truncated
        ret = float(np.sum(rewards))
        baseline = ret if episode == 0 else 0.9 * baseline + 0.1 * ret
        loss = -(ret - baseline) * torch.stack(logps).sum() / len(logps)
        opt.zero_grad()
        loss.backward()
        opt.step()
        returns.append(ret)
        episode += 1
    env.close()
    return net, {
        "episodes": episode,
        "first_return": returns[0],
        "last_returns_mean": float(np.mean(returns[-10:])),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="circle-10", help="the training scenario (default circle-10)")
    p.add_argument("--minutes", type=float, default=3.0, help="training time (default 3 minutes)")
    p.add_argument("--episodes", type=int, default=100_000, help="at most this many training episodes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--suite", default="quick", help="the benchmark suite: quick (default), full or a study file"
    )
    p.add_argument("--out", default="runs/benchmark/quick", help="the benchmark's folder (baselines reused)")
    p.add_argument("--weights", default="runs/policy.pt", help="where to save the trained weights")
    p.add_argument("--workers", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(1)
    net, log = train(args.scenario, args.minutes, args.episodes, args.seed)
    print(f"trained {log['episodes']} episodes: return {log['first_return']:.3f} first, "
          f"{log['last_returns_mean']:.3f} over the last 10")  # fmt: skip
    weights = Path(args.weights)
    weights.parent.mkdir(parents=True, exist_ok=True)
    torch.save(net.state_dict(), weights)
    robot_box = gymnasium.make(f"simcrowd/{args.scenario}-v0").action_space
    assert isinstance(robot_box, gymnasium.spaces.Box)
    policy = Deterministic(net, robot_box.low.astype(np.float64), robot_box.high.astype(np.float64))
    # The weights' digest enters the planner's episode keys: retrained weights rerun its episodes.
    register_planner(
        "reinforce", policy_planner(policy, name="reinforce", flatten=True, digest=file_digest(weights))
    )
    result = run_benchmark(["reinforce"], args.out, suite=args.suite, workers=args.workers, progress=False)
    print(result["report"]["table"], end="")
    print(f"{result['total']} episodes: {result['skipped']} stored already, {result['done']} run, "
          f"{result['failed']} failed; report: {result['report']['paths']['markdown']}")  # fmt: skip


if __name__ == "__main__":
    main()
