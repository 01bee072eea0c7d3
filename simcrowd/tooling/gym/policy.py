"""Learned policies as planners: a policy trained in :class:`~simcrowd.tooling.gym.env.SimcrowdEnv` (a
function of its observation, or a Stable-Baselines3 model file) becomes a Planner, so it is run,
studied and benchmarked (``simcrowd benchmark``) exactly as simcrowd's planners are.

The planner hands the policy the observation the environment would (:func:`encode_observation`,
the environment's own encoding) and clips its action to the action space, as ``env.step`` does;
so the episode a policy drives as a planner is the one it drives in the environment::

    from simcrowd import register_planner
    from simcrowd.tooling.gym.policy import policy_planner, sb3_policy

    register_planner("my-ppo", policy_planner(sb3_policy("ppo.zip"), name="my-ppo", flatten=True))

or, in a module of one's own, ``planner = policy_planner(...)`` and ``simcrowd benchmark
mymodule:planner``. A policy's ``simcrowd_digest`` (its weights' digest; :func:`sb3_policy` sets it
from the file) enters its episodes' keys: retrained weights rerun its episodes.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import Forecast, Observation, PlanResult, PlanStatus
from simcrowd.simulation.robots.diff_drive import DiffDriveParams
from simcrowd.tooling.gym.env import DEFAULT_K, action_space, encode_observation, observation_space

Policy = Callable[[Any], Any]  # the environment's observation (a dict, or flat) -> an action (v, w)


@dataclass
class PolicyPlanner:
    """``policy`` as a Planner for ``robot`` at ``control_dt_s``. ``k``: the pedestrian slots it was
    trained with; ``forecast``: it reads the forecast keys (the environment was made with a
    predictor); ``flatten``: it takes the flat vector ``gymnasium.wrappers.FlattenObservation``
    gives. An action that is not two finite numbers is a failed step (``FALLBACK_BRAKE``, zero
    command), not an exception; a policy with a ``reset()`` is reset at each episode."""

    policy: Policy
    robot: DiffDriveParams
    control_dt_s: float
    name: str = "policy"
    k: int = DEFAULT_K
    forecast: bool = False
    flatten: bool = False
    space: spaces.Dict = field(init=False, repr=False)
    box: spaces.Box = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.k, bool) or not isinstance(self.k, int) or self.k < 1:
            raise ConfigError(
                f"{self.name}: k: expected a positive number of pedestrian slots, found {self.k!r}"
            )
        if not callable(self.policy):
            raise ConfigError(
                f"{self.name}: policy: expected a function of the observation, found {self.policy!r}"
            )
        self.space = observation_space(self.robot, self.k, forecast=self.forecast)
        self.box = action_space(self.robot)

    @property
    def uses_forecast(self) -> bool:
        return self.forecast

    @property
    def n_samples(self) -> int:  # the environment's observation holds no samples
        return 0

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        obs: Any = encode_observation(observation, forecast, self.space, self.k)
        if self.flatten:
            obs = spaces.flatten(self.space, obs)
        # In the action space's dtype (float32), as the environment receives it, then as env.step reads it.
        a = np.asarray(self.policy(obs), dtype=self.box.dtype).astype(np.float64).reshape(-1)
        if a.shape != (2,) or not np.isfinite(a).all():
            return PlanResult(PlanStatus.FALLBACK_BRAKE, np.zeros(2), solve_time_s=time.perf_counter() - t0)
        cmd = np.clip(a, self.box.low, self.box.high)
        return PlanResult(PlanStatus.SOLVED, cmd, solve_time_s=time.perf_counter() - t0)


def policy_planner(
    policy: Policy,
    *,
    name: str = "policy",
    k: int = DEFAULT_K,
    forecast: bool = False,
    flatten: bool = False,
    digest: str | None = None,
) -> Callable[..., PolicyPlanner]:
    """A planner factory (``factory(robot=..., control_dt_s=...)``) of ``policy``, for
    ``register_planner`` or a module's attribute (``simcrowd benchmark mymodule:planner``).
    ``digest``: what identifies its weights (default: the policy's ``simcrowd_digest``)."""

    def factory(robot: DiffDriveParams, control_dt_s: float) -> PolicyPlanner:
        return PolicyPlanner(policy, robot, control_dt_s, name=name, k=k, forecast=forecast, flatten=flatten)

    factory.simcrowd_digest = digest or getattr(policy, "simcrowd_digest", None)  # type: ignore[attr-defined]
    factory.__qualname__ = f"policy_planner({name!r})"
    return factory


def file_digest(path: str | os.PathLike[str]) -> str:
    """sha256 of a weights file: a policy's ``simcrowd_digest``."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class SB3Policy:
    """A Stable-Baselines3 model as a policy: its deterministic action for the observation."""

    def __init__(self, model: Any, digest: str) -> None:
        self.model, self.simcrowd_digest = model, digest

    def __call__(self, obs: Any) -> Any:
        action, _ = self.model.predict(obs, deterministic=True)
        return action


def sb3_policy(path: str | os.PathLike[str], *, algorithm: str = "PPO") -> SB3Policy:
    """The Stable-Baselines3 model saved at ``path`` (``model.save(...)``), loaded with
    ``stable_baselines3.<algorithm>.load`` on the CPU. Stable-Baselines3 is not a simcrowd
    dependency: it is imported here, when asked for."""
    if not Path(path).is_file():
        raise ConfigError(f"{path}: no such Stable-Baselines3 model file")
    try:
        import stable_baselines3 as sb3
    except ImportError:
        raise ConfigError(
            f"{path}: loading a Stable-Baselines3 model needs the package stable-baselines3 (not installed)"
        ) from None
    cls = getattr(sb3, algorithm, None)
    if cls is None or not hasattr(cls, "load"):
        raise ConfigError(
            f"{path}: algorithm: expected a stable_baselines3 algorithm (PPO, SAC, ...), found {algorithm!r}"
        )
    return SB3Policy(cls.load(str(path), device="cpu"), file_digest(path))
