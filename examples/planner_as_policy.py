"""Score a simcrowd planner and a learned policy the same way, through the Gymnasium environment.

The MPC (or any registered planner) answers each step through ``PlannerPolicy``; a learned policy
answers from the observation alone (here a tiny torch network, untrained, standing in for yours).
Both episodes end with ``info["metrics"]``, the dict ``run_episode`` returns, so their rows below
are measured by the same code.

    .venv/bin/python examples/planner_as_policy.py --scenario circle-10 --planner mpc --episodes 2
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels; registers the envs

# isort: split
import argparse
from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
import torch

from simcrowd.tooling.gym.env import PlannerPolicy

COLUMNS = ("success", "collision", "timeout", "time_to_goal_s", "path_length_ratio", "min_distance_m")


class LearnedPolicy:
    """A stand-in for a trained network: flat observation -> (v, w) within the action Box."""

    def __init__(self, env: gymnasium.Env[Any, Any], seed: int = 0) -> None:
        torch.manual_seed(seed)
        self.flatten = gymnasium.wrappers.FlattenObservation(env)
        n = int(np.prod(self.flatten.observation_space.shape or (0,)))
        self.net = torch.nn.Sequential(torch.nn.Linear(n, 64), torch.nn.Tanh(), torch.nn.Linear(64, 2))
        box = env.action_space
        assert isinstance(box, gymnasium.spaces.Box)
        self.low, self.high = box.low, box.high

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        x = torch.as_tensor(
            gymnasium.spaces.flatten(self.flatten.env.observation_space, obs), dtype=torch.float32
        )
        with torch.no_grad():
            a = torch.tanh(self.net(x / 10.0)).numpy()
        a[0] = 0.5 * (a[0] + 1.0)  # drive forward: a policy that stays still learns nothing
        return (self.low + (a + 1.0) / 2.0 * (self.high - self.low)).astype(np.float32)


def run(
    env: gymnasium.Env[Any, Any], act: Callable[[Any], Any], seed: int, reset: Callable[[], None]
) -> dict:
    obs, _ = env.reset(seed=seed)
    reset()
    total = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(act(obs))
        total += float(reward)
        if terminated or truncated:
            return {"return": total, "end": info["end_reason"], **{k: info["metrics"][k] for k in COLUMNS}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="circle-10")
    p.add_argument("--planner", default="mpc")
    p.add_argument("--predictor", default="social-pec")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--data", help="ETH/UCY folder for replayed scenarios")
    args = p.parse_args()
    torch.set_num_threads(1)
    # The same environment for both: the planner's forecasts come from the env's predictor, and a
    # learned policy may read them from the observation ("forecast", "forecast_cov").
    env = gymnasium.make(
        f"simcrowd/{args.scenario}-v0",
        predictor=args.predictor,
        data_dir=args.data,
        terminate_on_collision=False,
    )
    planner = PlannerPolicy(env, args.planner)
    learned = LearnedPolicy(env)
    print(f"{'policy':<14} {'seed':>4} {'return':>7} {'end':<8} " + " ".join(f"{c:>17}" for c in COLUMNS))
    for seed in range(args.episodes):
        for name, act, reset in ((args.planner, planner, planner.reset), ("learned", learned, lambda: None)):
            row = run(env, act, seed, reset)
            cells = " ".join(f"{row[c]:>17.3f}" for c in COLUMNS)
            print(f"{name:<14} {seed:>4} {row['return']:>7.3f} {row['end']:<8} {cells}")
    env.close()


if __name__ == "__main__":
    main()
