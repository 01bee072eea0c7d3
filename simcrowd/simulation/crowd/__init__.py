"""The crowd: what moves the pedestrians.

Sources: recorded tracks (replay), Social-PEC in closed loop (from a recorded window or a synthetic
spawn), and replay with hand-over to the model near the robot. Simulated pedestrians move by one
of the crowd models of :mod:`simcrowd.simulation.crowd.state`; the reactive one adds each
pedestrian's goal and reciprocal collision avoidance (:mod:`simcrowd.simulation.crowd.avoidance`)
to Social-PEC's intent.
:mod:`simcrowd.simulation.crowd.validation` compares a simulated crowd with the recordings.
"""

from simcrowd.simulation.crowd.build import build_crowd
from simcrowd.simulation.crowd.replay import GroundTruth, Oracle, recorded_crowd
from simcrowd.simulation.crowd.spawns import spawn_pedestrians
from simcrowd.simulation.crowd.state import PRE, Crowd

__all__ = ["PRE", "Crowd", "GroundTruth", "Oracle", "build_crowd", "recorded_crowd", "spawn_pedestrians"]
