"""Planners by name, all behind :class:`simcrowd.core.interfaces.Planner`."""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.interfaces import Planner
from simcrowd.core.options import Option, check_options, declared, plain
from simcrowd.core.plugins import Plugin, Registry
from simcrowd.simulation.planners.baselines import GoToGoal, StandStill, StopAndWait
from simcrowd.simulation.planners.conformance import PlannerConformanceError, check_planner
from simcrowd.simulation.planners.dwa import DWA
from simcrowd.simulation.planners.mpc.ipopt import IpoptMPC
from simcrowd.simulation.planners.mpc.model import Limits, MPCConfig
from simcrowd.simulation.planners.mpc.qp import MPC, MPC_OPTIONS, make_mpc
from simcrowd.simulation.planners.orca import ORCA
from simcrowd.simulation.planners.social_force import SocialForce
from simcrowd.simulation.robots.diff_drive import DiffDriveParams


def _ipopt_config(options: Mapping[str, Any]) -> tuple[MPCConfig, dict[str, Any]]:
    """The MPCConfig of flat ``options`` and the rest (the planner's own), as make_mpc splits them."""
    cfg = {k: v for k, v in options.items() if k in MPC_CONFIG_OPTIONS}
    return MPCConfig(**cfg), {k: v for k, v in options.items() if k not in cfg}


def make_mpc_ipopt(robot: DiffDriveParams, control_dt_s: float, **options: Any) -> IpoptMPC:
    """The IPOPT reference with the same flat options as ``make_mpc`` (MPCConfig's and n_samples)."""
    check_options(MPC_OPTIONS, options, owner="mpc-ipopt")
    cfg, rest = _ipopt_config(options)
    return IpoptMPC(robot=robot, control_dt_s=control_dt_s, config=cfg, **rest)


MPC_CONFIG_OPTIONS = declared(MPCConfig)
# Each planner's options, as declared beside their fields (simcrowd/core/options.py). The label (``name``)
# is no option here: make_planner's name is the registered one.
_MPC = {k: v for k, v in MPC_OPTIONS.items() if k != "name"}

# The one registry of planners: simcrowd's own below, then register_planner's, the installed
# packages' entry points (group "simcrowd.planners") and package.module:attr (simcrowd/core/plugins.py).
# A factory is called with robot= and control_dt_s= and its options; those two and the label are
# no plugin's options.
REGISTRY = Registry("planner", "simcrowd.planners", call_with=("robot", "control_dt_s"), reserved=("name",))
for _name, _factory, _options in (
    ("stand-still", StandStill, declared(StandStill)),
    ("go-to-goal", GoToGoal, declared(GoToGoal)),
    ("stop-and-wait", StopAndWait, declared(StopAndWait)),
    ("mpc", make_mpc, _MPC),
    ("mpc-mean", functools.partial(make_mpc, mean_only=True), _MPC),
    ("mpc-ipopt", make_mpc_ipopt, _MPC),
    ("orca", ORCA, declared(ORCA)),
    ("dwa", DWA, declared(DWA)),
    ("social-force", SocialForce, declared(SocialForce)),
):
    REGISTRY.register(_name, _factory, options=_options, origin="builtin", identity=f"simcrowd {_name}")

# Read-only views of the registry (name -> factory, name -> options); iterating them reads the
# installed entry points.
PLANNERS: Mapping[str, Callable[..., Planner]] = REGISTRY.mapping()
OPTIONS: Mapping[str, dict[str, Option]] = REGISTRY.options_mapping()


def register_planner(
    name: str,
    factory: Callable[..., Planner],
    *,
    options: Mapping[str, Option] | type | None = None,
    replace: bool = False,
) -> None:
    """Make ``factory`` the planner ``name`` everywhere a planner name goes (``simcrowd run
    --planner``, studies, batches, ``simcrowd benchmark``). It is called as ``factory(robot=...,
    control_dt_s=..., **options)``. ``options``: what it takes, as a mapping of
    :class:`simcrowd.core.options.Option` or a dataclass declaring them beside its fields (default: the
    factory's own fields, when it is such a dataclass); each is checked as simcrowd's own are. A name
    given before is refused unless ``replace``."""
    REGISTRY.register(name, factory, options=options, replace=replace)


def planner_plugin(name: str) -> Plugin:
    """The registry's entry for ``name`` (a registered name, an installed one, or module:attr)."""
    return REGISTRY.get(name)


def planner_options(name: str) -> dict[str, Option]:
    """The options planner ``name`` takes, each with its type and range."""
    return REGISTRY.get(name).options


def option_texts(pairs: Iterable[str]) -> dict[str, str]:
    """``KEY=VALUE`` planner options as text, for :func:`parse_options` (``--option``); a pair
    without ``=`` or a key given twice is refused in one line."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--option {pair!r}: expected KEY=VALUE, e.g. delta=0.01")
        if key in out:
            raise ConfigError(f"--option {key}: given twice ({out[key]!r} and {text!r})")
        out[key] = text.strip()
    return out


def parse_options(name: str, texts: Mapping[str, str]) -> dict[str, object]:
    """Command-line ``KEY=VALUE`` texts as planner ``name``'s typed options (``--option``), each
    read as its declared type and checked; an unknown key names the closest real one."""
    options = planner_options(name)
    out: dict[str, object] = {}
    for key, text in texts.items():
        if key not in options:
            raise UnknownNameError(f"option of planner {name!r}", key, options)
        out[key] = options[key].parse(text, owner=name, key=key)
    return out


def planner_spec(text: str, shared: Mapping[str, str] | None = None) -> tuple[str, dict[str, object]]:
    """``NAME[:KEY=VALUE,...]``, a planner with its options in one text (the benches' ``--planner``):
    its name and options, ``shared`` ones (``--option`` texts) beneath its own, each read as its
    declared type by :func:`parse_options`."""
    name, _, rest = text.partition(":")
    own = option_texts(kv for kv in rest.split(",") if kv)
    return name, parse_options(name, {**(shared or {}), **own})


# Plugin configurations that passed check_planner in this process (name, robot, period, options).
_CHECKED: set[tuple[str, str, float, str]] = set()


def _conforms(
    plugin: Plugin, robot: DiffDriveParams, control_dt_s: float, options: Mapping[str, Any]
) -> None:
    """A plugin's planner (not simcrowd's own: the tests check those) through check_planner, once per
    configuration per process, on an instance of its own: a refusal is one line naming the check."""
    key = (plugin.name, repr(robot), control_dt_s, repr(sorted(options.items())))
    if plugin.builtin or key in _CHECKED:
        return
    try:
        check_planner(plugin.factory(robot=robot, control_dt_s=control_dt_s, **options), robot)
    except PlannerConformanceError as e:
        raise PlannerConformanceError(
            f"planner {plugin.name!r} ({plugin.identity}) fails check_planner: {e}"
        ) from None
    _CHECKED.add(key)


def make_planner(name: str, *, robot: DiffDriveParams, control_dt_s: float, **overrides: Any) -> Planner:
    """A registered planner for ``robot`` at ``control_dt_s``, e.g. ``make_planner('stop-and-wait',
    robot=DIFF_DRIVE, control_dt_s=0.1, stop_distance_m=0.8)``. Every option is checked against its
    declaration first: a refusal is one ConfigError line naming the option, the value and what it takes."""
    check_planner_args(name, robot, control_dt_s, "make_planner")
    overrides = {k: plain(v) for k, v in overrides.items()}
    plugin = REGISTRY.get(name)
    check_options(plugin.options, overrides, owner=name)
    control_dt_s = float(control_dt_s)
    _conforms(plugin, robot, control_dt_s, overrides)
    planner: Planner = plugin.factory(robot=robot, control_dt_s=control_dt_s, **overrides)
    return planner


def check_planner_args(name: object, robot: object, control_dt_s: object, where: str) -> None:
    """The types and ranges of a planner's name, robot and control period, each refused in one
    line (a robot's name for its parameters, a period of zero or of text)."""
    if not isinstance(name, str):
        raise ConfigError(
            f"{where}: name: expected a planner's name (str), found {type(name).__name__} {name!r}"
        )
    if not isinstance(robot, DiffDriveParams):
        raise ConfigError(
            f"{where}: robot: expected the robot's parameters (simcrowd.simulation.robots.make_robot(name)), "
            f"found {type(robot).__name__} {robot!r}"
        )
    ok = isinstance(control_dt_s, numbers.Real) and not isinstance(control_dt_s, bool)
    if not (ok and math.isfinite(control_dt_s) and control_dt_s > 0):  # type: ignore[arg-type, operator]
        raise ConfigError(
            f"{where}: control_dt_s: expected a positive number of seconds, found {control_dt_s!r}"
        )


def validate_planner(name: str, *, robot: DiffDriveParams, control_dt_s: float, **overrides: Any) -> None:
    """Refuse what :func:`make_planner` would refuse, without building a solver where that is slow
    (the IPOPT reference's NLP takes about a second): a study checks every grid point with it."""
    if name != "mpc-ipopt":
        make_planner(name, robot=robot, control_dt_s=control_dt_s, **overrides)
        return
    check_planner_args(name, robot, control_dt_s, "validate_planner")
    overrides = {k: plain(v) for k, v in overrides.items()}
    check_options(planner_options(name), overrides, owner=name)
    cfg, _ = _ipopt_config(overrides)
    Limits.of(robot, cfg)  # IpoptMPC's own checks: these limits and a positive period
    if not control_dt_s > 0:
        raise ConfigError(f"{name}: control_dt_s: expected a positive period, found {control_dt_s}")


__all__ = [
    "DWA",
    "MPC",
    "OPTIONS",
    "ORCA",
    "PLANNERS",
    "REGISTRY",
    "GoToGoal",
    "IpoptMPC",
    "PlannerConformanceError",
    "SocialForce",
    "StandStill",
    "StopAndWait",
    "check_planner",
    "make_mpc",
    "make_mpc_ipopt",
    "make_planner",
    "parse_options",
    "planner_options",
    "planner_plugin",
    "register_planner",
    "validate_planner",
]
