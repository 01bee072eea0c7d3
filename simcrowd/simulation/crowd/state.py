"""The crowd's state and how simulated pedestrians take their next step.

The crowd lives on the data's 0.4 s ticks. Every pedestrian that will ever appear has a slot; a
slot is either replayed (its recorded position at each tick) or simulated from some tick on. A
simulated pedestrian moves by one of the crowd models:

- ``reactive`` (the default): Social-PEC's predicted next step from the last 8 ticks of everyone,
  the robot included, is the pedestrian's intent; a pull toward its own goal sits on top, so it
  gets where it is going; ORCA (:mod:`simcrowd.simulation.crowd.avoidance`) then turns that preferred
  velocity into one that walks into nobody. Group members keep a smaller distance from each other.
  In both this and ``orca`` the preferred velocity toward the one ahead is capped by the headway
  it needs at that speed (:func:`headway_cap`), and at a passage one person wide whoever comes
  later waits outside (:func:`simcrowd.simulation.crowd.walls.yield_at_passages`).
- ``social-pec``: Social-PEC's next step as it is (the model alone; people pass through each other);
- ``orca``: ORCA alone, walking straight to the goal at the pedestrian's preferred speed;
- ``cv``: constant velocity, avoiding nobody.

Between ticks the world interpolates linearly, which is exact for ORCA's constant-velocity steps.
Among static obstacles every simulated pedestrian routes around them, ORCA avoids them, a step
from the model or constant velocity is kept out of them, and whoever still overlaps one after a
tick is pushed out (:mod:`simcrowd.simulation.crowd.walls`); replayed pedestrians are never moved.
Randomness comes from one generator drawn in a fixed shape per tick, so the same seed gives the
same crowd with or without the robot (the counterfactual that disturbance is measured against).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from simcrowd.core.errors import ConfigError, ScenarioError, UnknownNameError
from simcrowd.core.obstacles import EMPTY, ObstacleMap
from simcrowd.core.roadmap import Roadmap
from simcrowd.core.timebase import DT_S, OBS_LEN
from simcrowd.core.types import History
from simcrowd.prediction.predictors.social_pec import SocialPECNet, rollout
from simcrowd.simulation.crowd.avoidance import CHORD_M, AvoidanceParams, Line, give_way, walk
from simcrowd.simulation.crowd.people import HEADWAY_A_M, HEADWAY_B_S, INATTENTIVE_SHARE, Traits
from simcrowd.simulation.crowd.walls import keep_out, route_map, toward_waypoints, yield_at_passages
from simcrowd.simulation.scenario import CROWD_MODELS

PRE = OBS_LEN - 1  # ticks of history before the episode's first tick
GOAL_REACHED_M = 1.0  # a simulated pedestrian leaves when this close to its goal
OVERSTAY_TICKS = 25  # a handed-over pedestrian leaves at most 10 s after its recorded exit
NEVER = np.iinfo(np.int64).max
MODELS_WITH_NET = ("reactive", "social-pec")
PED_SHARE = 0.5  # ORCA's reciprocal split between two pedestrians
ROBOT_TAU_S = 0.4  # nobody aware of the robot walks into it within this time, whatever their share
# In a jam someone has to give: the robot's disc outweighs a pedestrian's tenfold, so people yield
# rather than walk into it (RVO2 keeps obstacles hard too), and herding a further tenfold, so that
# someone hemmed in before a moving robot stands rather than is driven.
ROBOT_JAM_WEIGHT = 10.0
NO_HERDING_WEIGHT = 10 * ROBOT_JAM_WEIGHT
HERDING_RANGE_M = 4.0  # centre distance within which people ahead of a moving robot are not herded
# People keep a little more room from a machine than from each other (who pass 0.1 m inside two
# radii): without it they graze a slow robot at the ticks' chords (contacts of 1-4 cm).
ROBOT_CLEARANCE_M = 0.1
# Nobody enters the world closer than this to the robot. A recording's tracks begin where the
# tracker first saw someone, at times beside the robot: in a crowd that reacts, such an entry
# waits (its whole recorded future one tick later) until the robot is this far away.
ENTRY_CLEARANCE_M = 2.0
WALKING_M_S = 0.2  # slower than this counts as standing (as in the validation)
STEP_ASIDE_M_S = 0.5  # someone standing, or a slow walker, can still step aside this fast
# Groups: walking together over the observed ticks, close and at nearly the same velocity.
GROUP_DISTANCE_M = 1.2
GROUP_VELOCITY_M_S = 0.3
GROUP_MIN_TICKS = 4
# A recorded pedestrian, simulated, heads for its own recorded position this many ticks (2 s) on:
# it keeps the recording's turns, pauses and pace, and rejoins its path after stepping aside. Its
# exit alone would have it walk a straight line, easier to forecast than any recorded person.
LOOKAHEAD_TICKS = 5
# A synthetic pedestrian's heading and pace wander (an Ornstein-Uhlenbeck offset from the straight
# line to its goal, at WANDER_TAU_S), sized so that the robot-free synthetic scenes turn and change
# speed from tick to tick as the recorded people do (validation's turn_p90_deg, speed_change_p90_m_s).
WANDER_TAU_S = 2.0
WANDER_HEADING_RAD = 0.22
WANDER_SPEED = 0.12
# "The one ahead" is in the walker's way (headway_cap) and within this angle of its direction, so
# that a neighbour close beside it is not: a modelling choice, not a measurement.
HEADWAY_CONE_RAD = np.radians(30.0)


@dataclass(frozen=True)
class CrowdModel:
    """How simulated pedestrians move (see the module docstring).

    ``goal_weight``: the share of the preferred velocity that heads straight for the goal at the
    pedestrian's preferred speed (the rest is Social-PEC's intent); ``robot_awareness``: the
    pedestrians' share of avoiding the robot (0 ignores it, 0.5 treats it as a pedestrian, 1 gives
    way completely); ``inattentive_share``: the share of pedestrians who notice the robot late or
    not at all (:mod:`simcrowd.simulation.crowd.people`); ``speed_margin``: how much faster than
    preferred ORCA may make someone walk.
    """

    name: str = "reactive"
    goal_weight: float = 0.7
    robot_awareness: float = 0.5
    inattentive_share: float = INATTENTIVE_SHARE
    speed_margin: float = 1.3
    avoidance: AvoidanceParams = field(default_factory=AvoidanceParams)

    def __post_init__(self) -> None:
        if self.name not in CROWD_MODELS:
            raise UnknownNameError("crowd model", self.name, CROWD_MODELS)
        for key in ("robot_awareness", "inattentive_share"):
            if not 0.0 <= getattr(self, key) <= 1.0:
                raise ConfigError(f"{key}: expected a number in [0, 1], found {getattr(self, key)}")

    @property
    def uses_net(self) -> bool:
        return self.name in MODELS_WITH_NET


def walking_groups(pos: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``(N, N)`` whether two pedestrians walk together over the ticks ``pos (T, N, 2)`` (``known
    (T, N)``): at least ``GROUP_MIN_TICKS`` known together, always within ``GROUP_DISTANCE_M`` and
    at velocities within ``GROUP_VELOCITY_M_S`` of each other."""
    both = known[:, :, None] & known[:, None, :]  # (T, N, N)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    vel = np.diff(pos, axis=0) / DT_S
    both_v = both[1:] & both[:-1]
    dv = np.linalg.norm(vel[:, :, None] - vel[:, None, :], axis=-1)
    close = np.where(both, d <= GROUP_DISTANCE_M, True).all(0)
    alike = np.where(both_v, dv <= GROUP_VELOCITY_M_S, True).all(0)
    g = close & alike & (both.sum(0) >= GROUP_MIN_TICKS)
    np.fill_diagonal(g, False)
    return g


def _herding_ahead(p: np.ndarray, robot_p: np.ndarray, robot_v: np.ndarray, aware: np.ndarray) -> np.ndarray:
    """``(n,)`` which of the walkers at ``p (n, 2)`` a moving robot could herd: ``aware`` of it, ahead
    of it along its heading and within HERDING_RANGE_M."""
    s = float(np.hypot(*robot_v))
    if s < 0.1:
        return np.zeros(len(p), bool)
    rel = p - robot_p
    return (rel @ (robot_v / s) > 0) & (np.linalg.norm(rel, axis=1) < HERDING_RANGE_M) & aware


def _no_herding(
    robot_v: np.ndarray, ahead: np.ndarray, vel: np.ndarray, v_pref: np.ndarray, v_free: np.ndarray
) -> Line:
    """For the walkers ``ahead (n,)`` of a moving robot (:func:`_herding_ahead`): walk no faster along
    its heading than they do now (``vel``), would like to (``v_pref``) or would over this tick were
    it not there (``v_free``, the avoidance among everyone else), whichever is slowest, and not
    away ahead of it at all unless all three do. ORCA alone lets a robot drive people before it;
    people step aside or stop instead, so in a jam this line outweighs the robot's disc: someone
    hemmed in stands, and a robot that drives on touches them."""
    u = robot_v / float(np.hypot(*robot_v))
    normal = np.broadcast_to(u, vel.shape).copy()
    bound = np.maximum(np.minimum.reduce([v_pref @ u, vel @ u, v_free @ u]), 0.0)
    return Line(normal, bound, np.where(ahead, NO_HERDING_WEIGHT, 0.0))


def headway_cap(
    p: np.ndarray,
    v_pref: np.ndarray,
    others_p: np.ndarray,
    others_v: np.ndarray,
    ignore: np.ndarray,
    lateral_m: float,
) -> np.ndarray:
    """``v_pref (n, 2)`` of walkers at ``p (n, 2)`` with each one's speed toward the one ahead capped
    at ``(d - a) / b``
    (HEADWAY_A_M, HEADWAY_B_S), ``d`` the centre distance to the nearest of ``others_p, others_v (M,
    2)`` ahead, as in single file: in the walker's way (within ``lateral_m``, a body radius in the
    crowd, of the line along its preferred direction; a neighbour staggered farther aside can zip
    past), within HEADWAY_CONE_RAD of that direction (not beside it) and not walking toward it
    (someone standing counts; someone coming the other way is left to the avoidance, which sees
    the closing speed). ``ignore (n, M)``: pairs that do not count (oneself, one's group)."""
    speed = np.linalg.norm(v_pref, axis=1)
    if not len(p) or not len(others_p):
        return v_pref
    u = v_pref / np.maximum(speed, 1e-9)[:, None]
    rel = others_p[None] - p[:, None]  # (n, M, 2)
    d = np.linalg.norm(rel, axis=-1)
    along = np.einsum("nmd,nd->nm", rel, u)
    across = np.abs(rel[..., 0] * u[:, None, 1] - rel[..., 1] * u[:, None, 0])
    ahead = (along > np.cos(HEADWAY_CONE_RAD) * d) & (across < lateral_m)
    ahead &= (u @ others_v.T > -WALKING_M_S) & (d > 1e-9) & ~ignore
    gap = np.where(ahead, d, np.inf)
    j = gap.argmin(axis=1)
    rows = np.arange(len(p))
    gap = gap[rows, j]
    cap = np.maximum((gap - HEADWAY_A_M) / HEADWAY_B_S, 0.0)
    # The velocity toward the one ahead is what closes the headway: capping only that component
    # leaves the sideways one, so a walker behind someone slower drifts into a free lane and
    # overtakes as people do, while straight behind it simply slows.
    n = rel[rows, j] / np.maximum(d[rows, j], 1e-9)[:, None]
    over = np.where(np.isfinite(gap), np.maximum((v_pref * n).sum(1) - cap, 0.0), 0.0)
    return v_pref - over[:, None] * n


@dataclass
class Crowd:
    """Every pedestrian slot over the episode's ticks (tick ``k`` is row ``PRE + k``).

    ``pos (PRE + K, P, 2)`` positions (NaN unknown); ``visible (PRE + K, P)`` whether the
    pedestrian is in the world at that tick; ``known`` whether the model may use the position
    (synthetic pedestrians have an invisible straight history before they enter); ``goal (P, 2)``;
    ``pref_speed (P,)`` m/s; ``model_from (P,)`` the tick from which the pedestrian is simulated
    (NEVER: replayed throughout); ``recorded_end (P,)`` its last recorded tick; ``stands (PRE + K,
    P)`` whether the recording has the pedestrian standing then (None: nobody is recorded), which a
    simulated one does too, wherever it is;
    ``traits``: who each one is (:class:`simcrowd.simulation.crowd.people.Traits`, drawn at :meth:`reset`);
    ``recorded (PRE + K, P, 2)`` the recording (NaN where there is none), which simulated recorded
    pedestrians follow (LOOKAHEAD_TICKS); ``wander (P, 2)`` each one's heading offset (rad) and log
    pace factor now (WANDER_TAU_S); ``obstacles``: the scene's static obstacles, which simulated
    pedestrians walk round (their roadmap is built for the ``bounds`` at the first step).
    """

    ids: np.ndarray
    pos: np.ndarray
    visible: np.ndarray
    known: np.ndarray
    goal: np.ndarray
    model_from: np.ndarray
    recorded_end: np.ndarray  # (P,) last recorded tick (NEVER // 2 for synthetic)
    bounds: np.ndarray  # (2, 2)
    radius_m: float
    net: SocialPECNet | None = None
    noise_scale: float = 1.0  # 0: the mean
    handover_distance_m: float | None = None
    tick: int = 0
    handed_over_at: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    model: CrowdModel = field(default_factory=CrowdModel)
    pref_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    robot_radius_m: float = 0.3
    stands: np.ndarray | None = None
    traits: Traits = field(default_factory=lambda: Traits.uniform(0))
    recorded: np.ndarray | None = None
    wander: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    obstacles: ObstacleMap = EMPTY
    _routes: tuple[bytes, Roadmap, np.ndarray] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.traits.attentive) != self.n_slots:
            self.traits = Traits.uniform(self.n_slots)
        if self.wander.shape != (self.n_slots, 2):
            self.wander = np.zeros((self.n_slots, 2))

    @property
    def n_slots(self) -> int:
        return len(self.ids)

    @property
    def reacts(self) -> bool:
        """Whether any pedestrian is (or may become) simulated, and so may react to the robot."""
        return bool((self.model_from != NEVER).any()) or self.handover_distance_m is not None

    @property
    def n_ticks(self) -> int:
        return self.pos.shape[0] - PRE

    def reset(self, rng: np.random.Generator) -> Crowd:
        """A fresh copy at tick 0 drawing from ``rng``, its people's traits first."""
        traits = Traits.draw(self.n_slots, self.model.inattentive_share, rng)
        wander = rng.standard_normal((self.n_slots, 2)) * [WANDER_HEADING_RAD, WANDER_SPEED]
        return self._copy(
            tick=0, handed_over_at=np.full(self.n_slots, np.nan), rng=rng, traits=traits, wander=wander
        )

    def fork(self) -> Crowd:
        """An independent copy at this tick that will draw the same random numbers: stepped with the
        same robot, it walks exactly as this crowd will (the oracle's look ahead)."""
        return self._copy(handed_over_at=self.handed_over_at.copy(), rng=copy.deepcopy(self.rng))

    def _copy(self, **changes: Any) -> Crowd:
        """A copy with its own arrays of what :meth:`step` writes, and ``changes``."""
        changes = {"wander": self.wander.copy(), **changes}
        return dataclasses.replace(
            self,
            pos=self.pos.copy(),
            visible=self.visible.copy(),
            known=self.known.copy(),
            model_from=self.model_from.copy(),
            recorded_end=self.recorded_end.copy(),
            stands=None if self.stands is None else self.stands.copy(),
            recorded=None if self.recorded is None else self.recorded.copy(),
            **changes,
        )

    def step(self, robot_track: np.ndarray | None) -> None:
        """Advance from tick k to k + 1. ``robot_track (8, 2)``: the robot at ticks k-7..k (None:
        no robot in the world, as in the counterfactual crowd)."""
        k, i = self.tick, PRE + self.tick
        if i + 1 >= self.pos.shape[0]:
            raise ScenarioError(f"the crowd has only {self.n_ticks} ticks; the episode ran past them")
        # Fixed shapes: the same draws with or without the robot.
        noise = self.rng.standard_normal((self.n_slots, 2))
        a = np.exp(-DT_S / WANDER_TAU_S)
        kick = self.rng.standard_normal((self.n_slots, 2)) * [WANDER_HEADING_RAD, WANDER_SPEED]
        self.wander = a * self.wander + np.sqrt(1 - a * a) * kick
        vis = self.visible[i]
        replayed = vis & (self.model_from > k)
        if self.handover_distance_m is not None and robot_track is not None:
            near = np.linalg.norm(self.pos[i] - robot_track[-1], axis=1) <= self.handover_distance_m
            newly = replayed & near
            self.model_from[newly] = k
            self.handed_over_at[newly] = k * DT_S
            replayed &= ~newly
        driven = vis & ~replayed
        if driven.any():
            nxt = self._next_positions(i, driven, robot_track, noise)
            if self.obstacles:
                # The last resort behind routing and avoidance: ORCA gives way on a wall's line only
                # in a jam that leaves no other way out, and the model-driven crowds have no
                # avoidance at all. Nobody ends a tick inside a wall or on its far side.
                nxt = keep_out(self.obstacles, self.pos[i, driven], nxt, self.radius_m, swept=False)
            self.pos[i + 1, driven] = nxt
        # Replayed slots keep their recording at i + 1; driven ones leave at their goal or the bounds.
        # A slot driven from k on owns its future: wipe the recording so it cannot reappear.
        self.visible[i + 1 :, driven] = False
        self.known[i + 1 :, driven] = False
        nxt = self.pos[i + 1, driven]
        stay = np.linalg.norm(nxt - self.goal[driven], axis=1) > GOAL_REACHED_M
        if self.stands is not None:  # someone standing near its exit stays as long as the recording does
            stay |= self.stands[i + 1, driven]
        stay &= (nxt >= self.bounds[0]).all(axis=1) & (nxt <= self.bounds[1]).all(axis=1)
        stay &= k + 1 <= self.recorded_end[driven] + OVERSTAY_TICKS
        idx = np.flatnonzero(driven)
        self.visible[i + 1, idx[stay]] = True
        self.known[i + 1, idx] = True
        if robot_track is not None and self.reacts:
            self._hold_entries(i, robot_track[-1])
        self.tick = k + 1

    def _hold_entries(self, i: int, robot_xy: np.ndarray) -> None:
        """Recorded pedestrians entering at row ``i + 1`` within ENTRY_CLEARANCE_M of the robot
        enter a tick later: their recorded future moves on by one row (the last one dropped)."""
        entering = self.visible[i + 1] & ~self.visible[i] & (self.model_from > i + 1 - PRE)
        entering &= np.linalg.norm(self.pos[i + 1] - robot_xy, axis=1) < ENTRY_CLEARANCE_M
        for j in np.flatnonzero(entering):
            for a in (self.pos, self.visible, self.known, self.stands, self.recorded):
                if a is not None:
                    a[i + 1 :, j] = a[i:-1, j].copy()
            if self.model_from[j] != NEVER:
                self.model_from[j] += 1
            self.recorded_end[j] += 1

    def roadmap(self) -> Roadmap:
        """The routes past the obstacles within the bounds, built once for those bounds (and shared
        by the copies made after)."""
        return self._route_data()[1]

    def _route_data(self) -> tuple[bytes, Roadmap, np.ndarray]:
        """The bounds' bytes, the roadmap for them and every slot's route from each node to its goal
        (goals stay put: the most expensive part of finding the next waypoint, done once)."""
        key = self.bounds.tobytes()
        if self._routes is None or self._routes[0] != key:
            roadmap = route_map(self.obstacles, self.radius_m, self.bounds)
            self._routes = (key, roadmap, roadmap.routes_to(self.goal))
        return self._routes

    def _velocities(self, i: int) -> np.ndarray:
        """``(P, 2)`` each slot's velocity over the last tick (zero where unknown)."""
        v = (self.pos[i] - self.pos[i - 1]) / DT_S if i > 0 else np.zeros((self.n_slots, 2))
        ok = self.known[i] & (self.known[i - 1] if i > 0 else False)
        return np.where(ok[:, None], v, 0.0)

    def _next_positions(
        self, i: int, driven: np.ndarray, robot_track: np.ndarray | None, noise: np.ndarray
    ) -> np.ndarray:
        """``(n, 2)`` the next positions of the ``driven (P,)`` slots under the crowd model."""
        m = self.model
        p = self.pos[i, driven]
        vel = self._velocities(i)
        # Whoever the recording has standing stands (in the reactive and ORCA crowds stepping aside
        # if need be) until it walks on.
        stands = np.zeros(len(p), bool) if self.stands is None else self.stands[i, driven]
        if m.name == "cv":
            return np.where(stands[:, None], p, self._within_reach(p, p + DT_S * vel[driven]))
        v_goal = self._toward_goal(i, driven, p)
        if m.name == "orca":
            v_pref = v_goal
        else:
            v_pec = (self._within_reach(p, self._social_pec_step(i, driven, robot_track, noise)) - p) / DT_S
            if m.name == "social-pec":
                return np.where(stands[:, None], p, p + DT_S * v_pec)
            v_pref = (1 - m.goal_weight) * v_pec + m.goal_weight * v_goal
        v_pref[stands] = 0.0
        rows = np.flatnonzero(self.visible[i])
        me = np.searchsorted(rows, np.flatnonzero(driven))
        hist = slice(i - PRE, i + 1)
        grouped = walking_groups(self.pos[hist, rows], self.known[hist, rows])[me]  # (n, M)
        # Group members walk close behind one another at their pace (most of the recordings' group
        # members ahead within the cone are under 1 m away, where the cap would hold them to a
        # crawl and split the group), and two who follow their recordings already keep the
        # recorded headway.
        follows = self._following(i)[rows]
        ignore = grouped | (follows[me, None] & follows[None, :])
        ignore[np.arange(len(me)), me] = True
        if self.obstacles:
            v_pref = yield_at_passages(
                self.obstacles, p, v_pref, self.pos[i, rows], vel[rows], me, self.radius_m
            )
        v_pref = headway_cap(p, v_pref, self.pos[i, rows], vel[rows], ignore, self.radius_m)
        v_max = m.speed_margin * np.maximum.reduce(
            [np.linalg.norm(v_pref, axis=1), self.pref_speed[driven], np.full(len(p), STEP_ASIDE_M_S)]
        )
        aware = self._aware_of_robot(driven, p, robot_track)
        if robot_track is not None and aware.any():
            robot_p, robot_v = robot_track[-1], (robot_track[-1] - robot_track[-2]) / DT_S
            clearance = self.traits.passing_m[driven] + self.robot_radius_m - self.radius_m
            v_pref[aware] = give_way(p[aware], v_pref[aware], robot_p, robot_v, clearance[aware])
        return self._avoid(i, driven, p, vel, v_pref, v_max, robot_track, aware, rows, me, grouped)

    def _within_reach(self, p: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        """The steps from ``p`` to ``nxt (n, 2)`` kept off the obstacles: the model knows nothing
        of walls, and an intent through one would have ORCA press people against it."""
        return keep_out(self.obstacles, p, nxt, self.radius_m, swept=True) if self.obstacles else nxt

    def _following(self, i: int) -> np.ndarray:
        """``(P,)`` whether each slot has a recording beyond row ``i`` to follow (or be replayed by)."""
        if self.recorded is None:
            return np.zeros(self.n_slots, bool)
        return np.isfinite(self.recorded[min(i + 1, self.recorded.shape[0] - 1), :, 0])

    def _toward_goal(self, i: int, driven: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``(n, 2)`` where the ``driven`` slots at ``p`` would walk on their own: a recorded one
        toward its recorded position LOOKAHEAD_TICKS on, in that time (at most speed_margin times
        its preferred speed); past its recording, and for synthetic ones, straight to the goal at the
        preferred speed, a synthetic one's heading and pace wandering about that line. Among
        obstacles each heads, at that pace, for the next waypoint of its route to where it would go."""
        idx = np.flatnonzero(driven)
        speed = self.pref_speed[idx]
        to_goal = self.goal[idx] - p
        v = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1), 1e-9)[:, None] * speed[:, None]
        own = np.zeros(len(idx), bool)
        target = self.goal[idx]
        if self.recorded is not None:
            last = np.minimum(self.recorded_end[idx] + PRE, self.recorded.shape[0] - 1)
            r = np.minimum(i + LOOKAHEAD_TICKS, last)
            ahead = self.recorded[r, idx]
            own = (r > i) & np.isfinite(ahead[:, 0])
            v_own = (ahead - p) / (np.maximum(r - i, 1) * DT_S)[:, None]
            cap = self.model.speed_margin * np.maximum(speed, STEP_ASIDE_M_S)
            v_own *= np.minimum(1.0, cap / np.maximum(np.linalg.norm(v_own, axis=1), 1e-9))[:, None]
            v[own] = v_own[own]
            target = np.where(own[:, None], ahead, target)
        if self.obstacles:
            _, roadmap, goal_routes = self._route_data()
            v = toward_waypoints(roadmap, p, target, v, None if own.any() else goal_routes[idx])
        synthetic = self.recorded_end[idx] >= NEVER // 4
        th, pace = self.wander[idx, 0], np.exp(self.wander[idx, 1])
        c, s = np.cos(th), np.sin(th)
        turned = np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1) * pace[:, None]
        return np.where((synthetic & ~own)[:, None], turned, v)

    def _aware_of_robot(
        self, driven: np.ndarray, p: np.ndarray, robot_track: np.ndarray | None
    ) -> np.ndarray:
        """``(n,)`` which of the ``driven`` slots at ``p (n, 2)`` heed the robot now: the attentive, and
        the inattentive once it is within their notice distance; nobody at awareness 0."""
        if robot_track is None or self.model.robot_awareness <= 0:
            return np.zeros(len(p), bool)
        gap = np.linalg.norm(p - robot_track[-1], axis=1) - self.radius_m - self.robot_radius_m
        return self.traits.attentive[driven] | (gap <= self.traits.notice_m[driven])

    def _avoid(
        self,
        i: int,
        driven: np.ndarray,
        p: np.ndarray,
        vel: np.ndarray,
        v_pref: np.ndarray,
        v_max: np.ndarray,
        robot_track: np.ndarray | None,
        aware: np.ndarray,
        rows: np.ndarray,
        me: np.ndarray,
        grouped: np.ndarray,
    ) -> np.ndarray:
        """Next positions by ORCA among everyone in the world: strangers keep two radii apart (walking
        the other way, their passing distance), group members less, and the robot is avoided with
        the model's ``robot_awareness`` share by those ``aware (n,)`` of it, who also never walk away
        ahead of it faster than they would anyway (nobody is herded: they step aside or stop).
        ``rows``: the slots in the world, ``me (n,)`` the driven ones' places among them, ``grouped
        (n, M)`` who walks with whom (:func:`walking_groups`)."""
        m = self.model
        # Walkers squeeze past each other (gap_m may be negative); someone standing gets the full
        # two radii, as the recordings show (validation's standing_contact).
        speed = np.linalg.norm(vel[rows], axis=1)
        still = speed < WALKING_M_S
        stranger = 2 * self.radius_m + np.where(still, CHORD_M, m.avoidance.gap_m)
        # Walking the other way, strangers keep the passing distance of the more tolerant of the
        # two (less the avoidance's overshoot); alongside, the close one; in between in proportion
        # to (1 - cos) / 2 of their headings.
        heading = vel[rows] / np.maximum(speed, 1e-9)[:, None]
        facing = (1 - heading[me] @ heading.T) / 2 * (~still[me, None] & ~still[None, :])
        passing = self.traits.passing_m[rows]
        pair = np.minimum(passing[me, None], passing[None, :]) - m.avoidance.passing_offset_m
        extra = np.maximum(pair - stranger[None, :], 0.0)
        # Two people who both follow their recordings already pass as they were recorded passing.
        follows = self._following(i)[rows]
        extra[follows[me, None] & follows[None, :]] = 0.0
        stranger_ij = stranger[None, :] + facing * extra
        radius = np.where(grouped, m.avoidance.group_gap_m, stranger_ij)
        radius[np.arange(len(me)), me] = np.nan  # not oneself
        share = np.full(radius.shape, PED_SHARE)
        # Everyone else keeps walking as they do over the tick: a recording's next tick is known,
        # the robot keeps its velocity.
        others_p = self.pos[i, rows]
        nxt = self.pos[i + 1, rows]
        others_v = np.where(np.isfinite(nxt), (nxt - others_p) / DT_S, vel[rows])
        tau = np.full(radius.shape, m.avoidance.tau_s)
        weight = np.ones(radius.shape)
        no_herding = None
        walls = self.obstacles if self.obstacles else None
        vel_d = vel[driven]
        if robot_track is not None and aware.any():
            robot_p, robot_v = robot_track[-1], (robot_track[-1] - robot_track[-2]) / DT_S
            ahead = _herding_ahead(p, robot_p, robot_v, aware)
            if ahead.any():
                # Where each of them would walk over this tick without the robot: the robot may
                # make them step aside or stop, never carry them forward beyond that.
                sub = np.flatnonzero(ahead)
                free_next, _ = walk(
                    p[sub], vel_d[sub], v_pref[sub], v_max[sub], others_p, others_v, radius[sub], share[sub],
                    me=me[sub], tau_s=tau[sub], weight=weight[sub], obstacles=walls,
                    obstacle_radius_m=self.radius_m, params=m.avoidance, dt_s=DT_S,
                )  # fmt: skip
                v_free = np.zeros_like(p)
                v_free[sub] = (free_next - p[sub]) / DT_S
                no_herding = _no_herding(robot_v, ahead, vel_d, v_pref, v_free)
            # The robot twice: anticipated with the awareness share over tau, and, since it does not
            # take its half, never walked into within ROBOT_TAU_S whoever has to give way.
            others_p = np.vstack([others_p, robot_p, robot_p])
            others_v = np.vstack([others_v, robot_v, robot_v])
            robot_gap = self.radius_m + self.robot_radius_m + CHORD_M + ROBOT_CLEARANCE_M
            n = len(me)
            robot_r = np.where(aware, robot_gap, np.nan)[:, None]  # NaN: not seen
            radius = np.hstack([radius, robot_r, robot_r])
            share = np.hstack([share, np.full((n, 1), m.robot_awareness), np.ones((n, 1))])
            tau = np.hstack([tau, np.full((n, 1), m.avoidance.tau_s), np.full((n, 1), ROBOT_TAU_S)])
            weight = np.hstack([weight, np.ones((n, 1)), np.full((n, 1), ROBOT_JAM_WEIGHT)])
        p_next, _ = walk(
            p,
            vel_d,
            v_pref,
            v_max,
            others_p,
            others_v,
            radius,
            share,
            me=me,
            tau_s=tau,
            weight=weight,
            extra=no_herding,
            obstacles=walls,
            obstacle_radius_m=self.radius_m,
            params=m.avoidance,
            dt_s=DT_S,
        )
        return p_next

    def _social_pec_step(
        self, i: int, driven: np.ndarray, robot_track: np.ndarray | None, noise: np.ndarray
    ) -> np.ndarray:
        """Social-PEC's next positions ``(n, 2)`` of the ``driven`` slots, everyone in context."""
        assert self.net is not None  # construction gives every crowd whose model needs it a net
        rows = np.flatnonzero(self.visible[i])  # everyone in the world is someone's context
        hist_p = self.pos[i - PRE : i + 1, rows].transpose(1, 0, 2)
        hist_m = self.known[i - PRE : i + 1, rows].T
        hist = History(np.where(hist_m[..., None], hist_p, 0.0), hist_m).filled()
        z = noise[rows]
        # The robot joins only when it is in someone's context: the model would mask it anyway,
        # and a batch one row longer changes float32 sums in the last bit.
        reach = self.net.config.context_radius_m
        if robot_track is not None and (
            reach is None or (np.linalg.norm(hist[:, -1] - robot_track[-1], axis=1) <= reach).any()
        ):
            hist = np.concatenate([hist, robot_track[None]], axis=0)
            z = np.concatenate([z, np.zeros((1, 2))], axis=0)
        with torch.inference_mode():
            paths, _ = rollout(
                self.net,
                torch.from_numpy(hist).float(),
                horizon=1,
                n_samples=1 if self.noise_scale else 0,
                noise=torch.from_numpy(z * self.noise_scale).float()[None, None]
                if self.noise_scale
                else None,
            )
        nxt = paths[0, : len(rows), 0].double().numpy()
        return nxt[driven[rows]]

    # ------------------------------------------------------------ reading the crowd

    def at_times(self, times_s: np.ndarray) -> np.ndarray:
        """Positions ``(n, P, 2)`` at ``times_s (n,)`` by linear interpolation between ticks; NaN
        where a pedestrian is absent at either neighbouring tick. Times must not pass the last
        computed tick."""
        u = np.asarray(times_s) / DT_S + PRE
        lo = np.clip(np.floor(u + 1e-9).astype(np.int64), 0, self.pos.shape[0] - 1)
        hi = np.minimum(lo + 1, self.pos.shape[0] - 1)
        f = (u - lo)[:, None, None]
        on_tick = np.abs(f) < 1e-9
        p = (1 - f) * self.pos[lo] + f * self.pos[hi]
        ok = self.visible[lo] & (self.visible[hi] | on_tick[:, :, 0])
        p = np.where(on_tick, self.pos[lo], p)
        return np.where(ok[..., None], p, np.nan)

    def ticks(self) -> np.ndarray:
        """Positions ``(k + 1, P, 2)`` at ticks 0..k so far, NaN where absent."""
        sl = slice(PRE, PRE + self.tick + 1)
        return np.where(self.visible[sl, :, None], self.pos[sl], np.nan)

    def recorded_future(self, slots: np.ndarray, times_s: np.ndarray) -> np.ndarray:
        """The recorded positions ``(M, H, 2)`` of ``slots`` at ``times_s (H,)`` (the oracle), held at
        their last recorded position after they leave."""
        u = np.clip(np.asarray(times_s) / DT_S + PRE, 0, self.pos.shape[0] - 1)
        last = np.minimum(self.recorded_end[slots] + PRE, self.pos.shape[0] - 1)
        uu = np.minimum(u[None, :], last[:, None])  # (M, H)
        lo = np.floor(uu).astype(np.int64)
        hi = np.minimum(lo + 1, last[:, None])
        f = (uu - lo)[..., None]
        cols = slots[:, None]
        return (1 - f) * self.pos[lo, cols] + f * self.pos[hi, cols]
