"""Learned policies as planners (simcrowd.tooling.gym.policy): the episode a policy drives as a planner is
the one it drives in the Gymnasium environment, and examples/train_policy.py trains one briefly and
benchmarks it beside the baselines."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from simcrowd import ConfigError, check_planner, load_scenario, run_episode  # noqa: E402
from simcrowd.core.types import PlanStatus  # noqa: E402
from simcrowd.simulation.factories import episode_predictor  # noqa: E402
from simcrowd.simulation.robots import DIFF_DRIVE  # noqa: E402
from simcrowd.tooling.gym.env import DEFAULT_K, observation_space  # noqa: E402
from simcrowd.tooling.gym.policy import PolicyPlanner, policy_planner, sb3_policy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


SPACE = observation_space(DIFF_DRIVE, DEFAULT_K, forecast=True)


def steer(flat: np.ndarray) -> np.ndarray:
    """A hand-made policy of the flat observation (as FlattenObservation gives it): at the goal,
    slower where a forecast comes within 1.5 m."""
    obs = gymnasium.spaces.unflatten(SPACE, flat)
    goal, near = obs["goal"], np.linalg.norm(obs["forecast"][:, :5], axis=-1)
    turn = float(np.arctan2(goal[1], goal[0]))
    slow = bool((near[obs["peds_mask"][:, -1] > 0] < 1.5).any())
    return np.array([(0.4 if slow else 0.8) * (abs(turn) < 0.6), 1.5 * turn])


def test_a_policy_as_planner_drives_the_episode_it_drives_in_the_env() -> None:
    sc = load_scenario("circle-5")
    env = gymnasium.wrappers.FlattenObservation(
        gymnasium.make("simcrowd/circle-5-v0", predictor="cv", time_limit_s=4.0, counterfactual=False)
    )
    obs, _ = env.reset(seed=2)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(steer(obs).astype(np.float32))
        done = terminated or truncated
    poses = env.unwrapped.result.log.robot_pose
    planner = policy_planner(steer, name="steer", flatten=True, forecast=True)(
        robot=DIFF_DRIVE, control_dt_s=0.1
    )
    assert isinstance(planner, PolicyPlanner) and planner.uses_forecast and planner.n_samples == 0
    check_planner(planner, DIFF_DRIVE)
    short = dataclasses.replace(sc, time_limit_s=4.0)  # as the env's time_limit_s= sets it
    r = run_episode(short, planner, episode_predictor("cv", sc), seed=2, counterfactual=False)
    assert r.log.end_reason == info["end_reason"]
    np.testing.assert_array_equal(r.log.robot_pose, poses)  # the very same episode, step for step
    assert float(np.ptp(poses[:, 0])) > 0.5  # and it moved: the policy was really asked


def test_a_policy_answering_nonsense_is_a_failed_step_not_an_exception() -> None:
    planner = PolicyPlanner(lambda obs: [np.nan, 0.0], DIFF_DRIVE, 0.1)
    sc = load_scenario("circle-5")
    r = run_episode(dataclasses.replace(sc, time_limit_s=1.0), planner, episode_predictor("cv", sc), seed=0)
    assert all(p.status is PlanStatus.FALLBACK_BRAKE for p in r.log.plans)
    with pytest.raises(ConfigError, match="k: expected a positive number of pedestrian slots"):
        PolicyPlanner(lambda obs: obs, DIFF_DRIVE, 0.1, k=0)


def test_a_stable_baselines3_model_loads_only_when_asked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such Stable-Baselines3 model file"):
        sb3_policy(tmp_path / "missing.zip")
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        (tmp_path / "ppo.zip").write_bytes(b"not read")
        with pytest.raises(ConfigError, match="needs the package stable-baselines3"):
            sb3_policy(tmp_path / "ppo.zip")


def test_a_stable_baselines3_model_file_is_benchmarked_as_the_env_runs_it(tmp_path: Path) -> None:
    """A PPO model trained for a few steps in the env, saved and loaded back by sb3_policy: as a
    planner it drives the very episode its model drives in the env (the same observations, so the
    same deterministic actions)."""
    sb3 = pytest.importorskip("stable_baselines3")
    make = dict(predictor="cv", time_limit_s=3.0, counterfactual=False)
    env = gymnasium.wrappers.FlattenObservation(gymnasium.make("simcrowd/circle-5-v0", **make))
    model = sb3.PPO("MlpPolicy", env, n_steps=32, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=32)
    model.save(tmp_path / "ppo.zip")
    policy = sb3_policy(tmp_path / "ppo.zip")
    obs, _ = env.reset(seed=1)
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        done = terminated or truncated
    poses = env.unwrapped.result.log.robot_pose
    planner = policy_planner(policy, name="ppo", flatten=True, forecast=True)(
        robot=DIFF_DRIVE, control_dt_s=0.1
    )
    check_planner(planner, DIFF_DRIVE)
    sc = load_scenario("circle-5")
    short = dataclasses.replace(sc, time_limit_s=3.0)
    r = run_episode(short, planner, episode_predictor("cv", sc), seed=1, counterfactual=False)
    np.testing.assert_array_equal(r.log.robot_pose, poses)
    assert planner.name == "ppo" and policy.simcrowd_digest == file_digest_of(tmp_path / "ppo.zip")


def file_digest_of(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_training_example_trains_and_benchmarks_its_policy(tmp_path: Path) -> None:
    suite = tmp_path / "mini-suite.toml"
    suite.write_text(
        textwrap.dedent("""\
        description = "Two synthetic scenarios of the quick suite, one baseline, cut to 4 s"
        scenarios = ["suite-synthetic-groups-3-6", "suite-synthetic-circle-r4-6"]
        predictors = ["cv"]
        seeds = [0]
        time_limit_s = 4.0

        [[planners]]
        name = "go-to-goal"
        """)
    )
    cmd = [sys.executable, str(ROOT / "examples" / "train_policy.py"), "--scenario", "circle-5", "--minutes",
           "5", "--episodes", "2", "--suite", str(suite), "--out", str(tmp_path / "bench"),
           "--weights", str(tmp_path / "policy.pt")]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "trained 2 episodes" in r.stdout and "| reinforce | cv |" in r.stdout
    assert "4 episodes: 0 stored already, 4 run, 0 failed" in r.stdout
    assert (tmp_path / "policy.pt").is_file() and (tmp_path / "bench" / "report" / "report.md").is_file()
