"""simcrowd: simulation-in-the-loop evaluation of robots navigating among people.

The public surface; everything else is internal and may move.
"""

from simcrowd.data import FOLDS, Windows, load_scene, load_split, read_scene_file
from simcrowd.errors import ConfigError, DataError, ScenarioError, SimCrowdError, UnknownNameError
from simcrowd.evaluation import evaluate
from simcrowd.forecast_metrics import best_of_k, displacement_errors, gaussian_nll
from simcrowd.interfaces import Predictor
from simcrowd.predictors.baselines import ConstantVelocity
from simcrowd.predictors.checkpoint import read_checkpoint, save_checkpoint
from simcrowd.predictors.conformance import ConformanceError, check_predictor
from simcrowd.predictors.registry import PREDICTORS, SocialPEC, make_predictor, shipped_weights
from simcrowd.predictors.social_pec import SocialPECConfig, SocialPECNet, rollout
from simcrowd.training import TrainConfig, train
from simcrowd.types import Forecast, History

__version__ = "0.1.0"

__all__ = [
    "FOLDS",
    "PREDICTORS",
    "ConfigError",
    "ConformanceError",
    "ConstantVelocity",
    "DataError",
    "Forecast",
    "History",
    "Predictor",
    "ScenarioError",
    "SimCrowdError",
    "SocialPEC",
    "SocialPECConfig",
    "SocialPECNet",
    "TrainConfig",
    "UnknownNameError",
    "Windows",
    "__version__",
    "best_of_k",
    "check_predictor",
    "displacement_errors",
    "evaluate",
    "gaussian_nll",
    "load_scene",
    "load_split",
    "make_predictor",
    "read_checkpoint",
    "read_scene_file",
    "rollout",
    "save_checkpoint",
    "shipped_weights",
    "train",
]
