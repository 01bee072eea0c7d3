"""Gymnasium environments: one per shipped scenario, ``simcrowd/<scenario-name>-v0``, and
``simcrowd/Scenario-v0`` for any scenario file or object (``gymnasium.make("simcrowd/Scenario-v0",
scenario="my.toml")``).

:func:`register_envs` runs at ``import simcrowd``. It is cheap: it lists the shipped scenario files
and registers entry-point strings, so neither torch nor MuJoCo is imported until an environment is
made; without gymnasium installed (``pip install 'simcrowd[gym]'``) it does nothing. The
environment itself is :class:`simcrowd.tooling.gym.env.SimcrowdEnv`.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

ENTRY_POINT = "simcrowd.tooling.gym.env:SimcrowdEnv"
ANY_SCENARIO_ID = "simcrowd/Scenario-v0"


def env_id(scenario: str) -> str:
    """The environment id of a shipped scenario, e.g. ``simcrowd/circle-10-v0``."""
    return f"simcrowd/{scenario}-v0"


def shipped_scenario_names() -> tuple[str, ...]:
    """The example scenarios' names, read from the package's files as
    ``simcrowd.simulation.scenario.scenario_names`` finds them (the benchmark suite's are reached
    through ``Scenario-v0``)."""
    root = Path(str(resources.files("simcrowd.scenarios")))
    skip = {"studies", "suite"}
    return tuple(p.stem for p in sorted(root.rglob("*.toml")) if not skip & set(p.relative_to(root).parts))


def env_ids() -> tuple[str, ...]:
    """Every id :func:`register_envs` registers: the shipped scenarios', then ``Scenario-v0``."""
    return (*(env_id(n) for n in shipped_scenario_names()), ANY_SCENARIO_ID)


def register_envs() -> tuple[str, ...]:
    """Register the environments with Gymnasium (again is a no-op); the ids, () without gymnasium."""
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:
        return ()
    for name in shipped_scenario_names():
        if env_id(name) not in registry:
            register(id=env_id(name), entry_point=ENTRY_POINT, kwargs={"scenario": name})
    if ANY_SCENARIO_ID not in registry:
        register(id=ANY_SCENARIO_ID, entry_point=ENTRY_POINT)
    return env_ids()


__all__ = ["ANY_SCENARIO_ID", "env_id", "env_ids", "register_envs", "shipped_scenario_names"]
