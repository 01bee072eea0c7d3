"""Gymnasium environment steps per second: random actions, one torch thread.

    .venv/bin/python bench/gym_speed.py --repeats 3

Each repeat runs ``--steps`` env steps (one control step each, 0.1 s of simulated time) from
``reset(seed=r)``, resetting whenever an episode ends (resets count in the time). Prints the median
over the repeats per environment, with and without a predictor in the observation.
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels; registers the envs

# isort: split
import argparse
import statistics
import time
from typing import Any

import gymnasium
import torch


def steps_per_s(env_id: str, steps: int, seed: int, **kwargs: Any) -> float:
    env = gymnasium.make(env_id, **kwargs)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - t0
    env.close()
    return steps / elapsed


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--data", help="ETH/UCY folder, for the replayed scenario")
    args = p.parse_args()
    torch.set_num_threads(1)
    cases = [
        ("simcrowd/circle-10-v0", {}),
        ("simcrowd/circle-10-v0", {"predictor": "cv"}),
        ("simcrowd/circle-10-v0", {"predictor": "social-pec"}),
        ("simcrowd/zara1-along-medium-v0", {"data_dir": args.data}),
    ]
    print(f"env steps per second, median of {args.repeats} x {args.steps} steps, 1 thread, random actions")
    print(f"{'environment':<34} {'observation':<22} {'steps/s':>8}")
    for env_id, kw in cases:
        if "zara1" in env_id and args.data is None:
            continue
        rates = [steps_per_s(env_id, args.steps, r, counterfactual=False, **kw) for r in range(args.repeats)]
        what = f"+ {kw['predictor']} forecasts" if "predictor" in kw else "state + pedestrians"
        print(f"{env_id:<34} {what:<22} {statistics.median(rates):>8.0f}")


if __name__ == "__main__":
    main()
