"""The crowd: what moves the pedestrians.

Sources: recorded tracks (replay), Social-PEC in closed loop (from a recorded window or a synthetic
spawn), and replay with hand-over to the model near the robot. Simulated pedestrians move by one
of the crowd models of :mod:`simcrowd.crowd.state`; the reactive one adds each pedestrian's goal and
reciprocal collision avoidance (:mod:`simcrowd.crowd.avoidance`) to Social-PEC's intent.
:mod:`simcrowd.crowd.validation` compares a simulated crowd with the recordings.
"""

from simcrowd.crowd.build import build_crowd
from simcrowd.crowd.replay import GroundTruth, Oracle, recorded_crowd
from simcrowd.crowd.spawns import spawn_pedestrians
from simcrowd.crowd.state import PRE, Crowd

__all__ = ["PRE", "Crowd", "GroundTruth", "Oracle", "build_crowd", "recorded_crowd", "spawn_pedestrians"]
