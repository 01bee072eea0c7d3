"""The Gymnasium environments: the real checker over every registered id, ends and rewards, the
vector API, and a planner as a policy scoring exactly as run_episode scores it."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import simcrowd  # noqa: E402, F401  (registers the environments)
from simcrowd.core.errors import ConfigError, UnknownNameError  # noqa: E402
from simcrowd.simulation.episode import run_episode  # noqa: E402
from simcrowd.simulation.factories import episode_planner, episode_predictor  # noqa: E402
from simcrowd.simulation.scenario import load_scenario, scenario_names  # noqa: E402
from simcrowd.tooling.gym import ANY_SCENARIO_ID, env_id, env_ids  # noqa: E402
from simcrowd.tooling.gym.env import CrowdNavReward, PlannerPolicy, SimcrowdEnv, StepOutcome  # noqa: E402

SHORT_S = 1.0  # the checker resets and steps a few times: a second of episode is plenty

SCENE = "".join(f"{10 * f}\t1\t0.0\t0.0\n" for f in range(150))  # one person standing at the origin


def scenario_file(tmp_path: Path, start: tuple[float, float], limit_s: float = 12.0) -> Path:
    (tmp_path / "standing.txt").write_text(SCENE)
    path = tmp_path / f"standing_{start[1]:g}.toml"
    path.write_text(
        f"time_limit_s = {limit_s}\n[robot]\nstart = [{start[0]}, {start[1]}]\ngoal = [4.0, {start[1]}]\n"
        '[pedestrians]\nsource = "replay"\nscene = "standing.txt"\n'
        "[bounds]\nmin = [-6.0, -5.0]\nmax = [6.0, 5.0]\n"
    )
    return path


def test_every_shipped_scenario_and_the_generic_id_are_registered() -> None:
    ids = set(env_ids())
    assert ids == {env_id(n) for n in scenario_names()} | {ANY_SCENARIO_ID}
    assert ids <= set(gymnasium.registry)


def test_registration_imports_no_environment_code() -> None:
    code = (
        "import sys, simcrowd, gymnasium; "
        "print(sys.modules.get('simcrowd.tooling.gym.env') is None, "
        "'simcrowd/circle-10-v0' in gymnasium.registry)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.split() == ["True", "True"]


@pytest.mark.parametrize("eid", env_ids())
def test_the_gymnasium_checker_passes(eid: str, request: pytest.FixtureRequest) -> None:
    kwargs: dict[str, object] = {"time_limit_s": SHORT_S, "render_mode": "rgb_array", "render_size_px": 128}
    if eid == ANY_SCENARIO_ID:
        kwargs["scenario"] = "circle-5"
    elif load_scenario(eid.removeprefix("simcrowd/").removesuffix("-v0")).uses_data:
        kwargs["data_dir"] = request.getfixturevalue("real_data")
    env = gymnasium.make(eid, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # The one advice left: the action Box is (v, w) in the robot's own limits, as asked, not [-1, 1].
    other = [str(w.message) for w in caught if "symmetric and normalized" not in str(w.message)]
    assert not other, other
    env.close()


def test_the_checker_with_forecasts_in_the_observation() -> None:
    env = SimcrowdEnv("circle-10", predictor="cv", time_limit_s=SHORT_S)
    check_env(env)
    obs, _ = env.reset(seed=0)
    assert env.raw_observation is not None and env.forecast is not None
    m = min(env.raw_observation.history.n_peds, env.k)
    assert m > 0 and obs["peds_mask"][:m, -1].all() and not obs["peds_mask"][m:].any()
    assert (obs["forecast_cov"][:m, :, 0] > 0).all() and (obs["forecast_cov"][:m, :, 2] > 0).all()


def test_pedestrians_are_seen_in_the_robot_frame_nearest_first() -> None:
    env = SimcrowdEnv("circle-10", time_limit_s=SHORT_S)
    obs, _ = env.reset(seed=3)
    raw = env.raw_observation
    assert raw is not None
    x, y, th = raw.pose
    now = raw.history.positions[:, -1]
    d = np.linalg.norm(now - [x, y], axis=1)
    j = int(np.argmin(d))
    c, s = np.cos(th), np.sin(th)
    want = [c * (now[j, 0] - x) + s * (now[j, 1] - y), -s * (now[j, 0] - x) + c * (now[j, 1] - y)]
    np.testing.assert_allclose(obs["peds"][0, -1], want, atol=1e-4)
    got = np.linalg.norm(obs["peds"][: len(d), -1], axis=1)
    assert np.all(np.diff(got[: min(len(d), env.k)]) >= -1e-5)  # nearest first
    gx, gy = raw.goal
    assert obs["goal"][2] == pytest.approx(np.hypot(gx - x, gy - y), abs=1e-4)


def drive(env: SimcrowdEnv, action: list[float], seed: int = 0) -> tuple[list[float], bool, bool, dict]:
    env.reset(seed=seed)
    rewards = []
    while True:
        _, r, terminated, truncated, info = env.step(np.array(action, dtype=np.float32))
        rewards.append(float(r))
        if terminated or truncated:
            return rewards, terminated, truncated, info


def test_goal_collision_and_time_limit_end_the_episode_as_gymnasium_says(tmp_path: Path) -> None:
    clear = SimcrowdEnv(scenario_file(tmp_path, (-4.0, 3.0)))
    rewards, terminated, truncated, info = drive(clear, [1.0, 0.0])
    assert terminated and not truncated and info["end_reason"] == "goal"
    assert rewards[-1] == 1.0 and info["metrics"]["success"] == 1.0

    blocked = SimcrowdEnv(scenario_file(tmp_path, (-4.0, 0.0)))
    rewards, terminated, truncated, info = drive(blocked, [1.0, 0.0])
    assert terminated and info["end_reason"] == "collision" and info["collision"]
    assert rewards[-1] == -0.25 and any(r < 0 for r in rewards[:-1])  # discomfort on the way in
    assert info["metrics"]["collision"] == 1.0 and info["metrics"]["success"] == 0.0
    # A time limit at that very step: still a collision (terminated), not a timeout (truncated).
    last = SimcrowdEnv(scenario_file(tmp_path, (-4.0, 0.0), limit_s=round(0.1 * len(rewards), 1)))
    cut, terminated, truncated, info = drive(last, [1.0, 0.0])
    assert len(cut) == len(rewards) and cut[-1] == -0.25
    assert terminated and not truncated and info["end_reason"] == "collision"
    assert info["metrics"]["collision"] == 1.0  # (its log ran to the limit: the timeout metric says so too)

    through = SimcrowdEnv(scenario_file(tmp_path, (-4.0, 0.0)), terminate_on_collision=False)
    rewards, terminated, _, info = drive(through, [1.0, 0.0])
    assert terminated and info["end_reason"] == "goal" and info["metrics"]["collision"] == 1.0
    assert rewards[-1] == 1.0 and rewards.count(-0.25) > 1  # every step in contact is penalised

    still = SimcrowdEnv(scenario_file(tmp_path, (-4.0, 3.0), limit_s=2.0))
    rewards, terminated, truncated, info = drive(still, [0.0, 0.0])
    assert truncated and not terminated and info["end_reason"] == "timeout"
    assert info["metrics"]["timeout"] == 1.0 and len(rewards) == 20  # 2 s at 10 Hz
    with pytest.raises(gymnasium.error.ResetNeeded):
        still.step(np.zeros(2, dtype=np.float32))


def test_the_reward_is_configurable(tmp_path: Path) -> None:
    seen: list[StepOutcome] = []

    def progress(o: StepOutcome) -> float:
        seen.append(o)
        return o.progress_m

    env = SimcrowdEnv(scenario_file(tmp_path, (-4.0, 3.0)), reward=progress)
    rewards, *_ = drive(env, [1.0, 0.0])
    assert sum(rewards) == pytest.approx(8.0 - 0.3, abs=0.2)  # metres gained: start to the tolerance
    assert seen[-1].reached_goal and all(o.dt_s == pytest.approx(0.1) for o in seen)
    assert CrowdNavReward(progress=2.0)(seen[0]) == pytest.approx(2.0 * seen[0].progress_m)


@pytest.mark.parametrize("clock", ["control", "ticks"])
def test_a_planner_as_policy_is_scored_as_run_episode_scores_it(clock: str) -> None:
    sc = load_scenario("circle-10")
    for planner, predictor in (("stop-and-wait", "cv"), ("go-to-goal", None)):
        want = run_episode(
            sc, episode_planner(planner, sc), episode_predictor(predictor or "cv", sc), seed=2,
            forecast_clock=clock,
        )  # fmt: skip
        env = SimcrowdEnv(
            sc, predictor=predictor, policy_name=planner, terminate_on_collision=False, forecast_clock=clock
        )
        policy = PlannerPolicy(env, planner)
        env.reset(seed=2)
        policy.reset()
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(policy())
            done = terminated or truncated
        got = info["metrics"]
        for m in (got, want.metrics):
            for k in [k for k in m if k.startswith("solve_time")]:
                m.pop(k)
        assert json.dumps(got, sort_keys=True) == json.dumps(want.metrics, sort_keys=True), planner
        assert env.result is not None and np.array_equal(env.result.log.robot_pose, want.log.robot_pose)
        assert env.result.predictor_calls == want.predictor_calls
        if predictor is not None:  # every step on the control clock; once a tick (and for newcomers)
            steps = len(want.log.control_time_s)
            assert (
                want.predictor_calls == steps if clock == "control" else 0 < want.predictor_calls < steps / 2
            )


def test_two_sub_environments_step_together_and_reset_on_their_own() -> None:
    envs = gymnasium.make_vec(
        "simcrowd/circle-5-v0", num_envs=2, vectorization_mode="sync", vector_kwargs={},
        time_limit_s=SHORT_S,
    )  # fmt: skip
    obs, _ = envs.reset(seed=[0, 1])
    assert obs["peds"].shape == (2, 10, 8, 2) and obs["robot"].shape == (2, 6)
    assert not np.array_equal(obs["peds"][0], obs["peds"][1])  # two seeds, two crowds
    ended = np.zeros(2, dtype=bool)
    for _ in range(12):
        obs, rewards, terminated, truncated, infos = envs.step(np.tile([0.5, 0.0], (2, 1)).astype(np.float32))
        assert rewards.shape == (2,) and obs in envs.observation_space
        ended |= terminated | truncated
        if ended.all():
            break
    assert ended.all() and "metrics" in infos
    envs.close()


def test_render_gives_a_top_down_image() -> None:
    env = SimcrowdEnv("circle-10", render_mode="rgb_array", render_size_px=160, time_limit_s=SHORT_S)
    env.reset(seed=0)
    a = env.render()
    env.step(np.array([1.0, 0.0], dtype=np.float32))
    b = env.render()
    assert a is not None and b is not None and a.shape == (160, 160, 3) and a.dtype == np.uint8
    assert len(np.unique(a.reshape(-1, 3), axis=0)) > 10 and not np.array_equal(a, b)


def test_bad_input_is_refused_in_one_line() -> None:
    with pytest.raises(UnknownNameError, match="did you mean 'corridor'"):
        gymnasium.make(ANY_SCENARIO_ID, scenario="corridr")
    with pytest.raises(ConfigError, match="give scenario="):
        gymnasium.make(ANY_SCENARIO_ID)
    with pytest.raises(UnknownNameError, match="unknown forecast clock 'tick'; did you mean 'ticks'"):
        SimcrowdEnv("circle-5", forecast_clock="tick")
    with pytest.raises(UnknownNameError, match=r"unknown forecast clock None \(valid: control, ticks\)"):
        SimcrowdEnv("circle-5", forecast_clock=None)  # type: ignore[arg-type]
    for bad in (-1, 2.7, True, 1001):
        with pytest.raises(ConfigError, match=f"n_samples: expected a whole number .* found {bad!r}$"):
            SimcrowdEnv("circle-5", predictor="cv", n_samples=bad)  # type: ignore[arg-type]
    env = SimcrowdEnv("circle-5", time_limit_s=SHORT_S)
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="two finite numbers"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ConfigError, match="uses forecasts"):
        PlannerPolicy(env, "stop-and-wait")
