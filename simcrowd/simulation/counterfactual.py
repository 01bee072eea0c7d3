"""The robot-free counterfactual crowd, computed once per (scenario, seed) and reused.

The counterfactual is the episode's crowd reset on a fresh copy of its stream and stepped with no
robot, so it depends on what builds the crowd (the scenario as loaded, with every axis written
into it; the seed; the recorded scene) and not on the planner or predictor. A study runs the same
(scenario, seed) once per planner: :class:`CounterfactualCache` keeps the crowd stepped furthest
so far and serves each episode the prefix it lasted. A prefix is exact: a step writes only rows
after its own tick and draws the same shapes whatever comes later, so the first ``n`` ticks of a
longer run are those of a run of ``n`` ticks (tested bit for bit).
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Hashable
from pathlib import Path

import numpy as np

from simcrowd.prediction.data import Scene, resolve_data_dir
from simcrowd.simulation.crowd import Crowd
from simcrowd.simulation.scenario import Scenario


def counterfactual_key(
    scenario: Scenario,
    seed: int,
    data_dir: str | os.PathLike[str] | None = None,
    scene: Scene | None = None,
) -> Hashable:
    """What the counterfactual crowd of an episode is a function of. The scenario itself, every
    field compared (its axes are written into it), rather than its name: two settings of one
    scenario share the name. Its path too (excluded from the scenario's equality), which places a
    scene file given relative to it; the data folder a named scene is read from; and a scene
    handed in already loaded, by identity (the cache keeps it alive, so the id stays its own)."""
    source = scenario.crowd.scene
    where: str | None = None
    if scene is None and source is not None:
        if not source.endswith(".txt"):
            where = str(resolve_data_dir(data_dir).resolve())
        elif scenario.path is None:  # a scene file relative to the working folder
            where = str(Path.cwd())
    return (scenario, scenario.path, int(seed), where, None if scene is None else id(scene))


class CounterfactualCache:
    """Counterfactual crowds by :func:`counterfactual_key`, the ``max_entries`` used last kept.

    ``hits``, ``misses`` and ``ticks_stepped`` count what it did: a hit that needs no more ticks
    than an earlier episode steps nothing. An entry is one crowd's arrays (0.6 MB for the densest
    shipped scenario, univ-handover-high), and the batch runs a (scenario, seed)'s episodes
    together, so the bound is generous; it keeps a long study's memory flat."""

    def __init__(self, max_entries: int = 64) -> None:
        if max_entries < 1:
            raise ValueError(f"CounterfactualCache: max_entries must be at least 1, found {max_entries}")
        self.max_entries = max_entries
        self._entries: OrderedDict[Hashable, tuple[Crowd, object]] = OrderedDict()
        self.hits = self.misses = self.ticks_stepped = 0

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        self._entries.clear()

    def ticks(self, key: Hashable, fresh: Crowd, n_ticks: int, keep: object = None) -> np.ndarray:
        """The counterfactual's positions ``(n_ticks + 1, P, 2)`` at ticks 0..n_ticks, NaN where
        absent. ``fresh``: the episode's own robot-free crowd at tick 0, stepped (and kept) on a
        miss; ``keep``: what the key refers to by identity, held as long as the entry."""
        entry = self._entries.pop(key, None)
        if entry is None:
            if fresh.tick != 0:
                raise ValueError(f"CounterfactualCache.ticks: the fresh crowd is at tick {fresh.tick}, not 0")
            self.misses += 1
            entry = (fresh, keep)
        else:
            self.hits += 1
        self._entries[key] = entry  # the most recently used last
        while len(self._entries) > self.max_entries:
            self._entries.popitem(last=False)
        crowd = entry[0]
        while crowd.tick < n_ticks:
            crowd.step(None)
            self.ticks_stepped += 1
        return crowd.ticks()[: n_ticks + 1]
