import numpy as np
import pytest
import torch

from simcrowd.core.types import Forecast, History
from simcrowd.prediction.predictors.baselines import ConstantVelocity
from simcrowd.prediction.predictors.conformance import ConformanceError, check_predictor
from simcrowd.prediction.predictors.registry import PREDICTORS, SocialPEC, make_predictor
from simcrowd.prediction.predictors.social_pec import SocialPECConfig, SocialPECNet


@pytest.mark.parametrize("name", sorted(PREDICTORS))
def test_every_registered_predictor_conforms(name: str) -> None:
    check_predictor(make_predictor(name))


class Unseeded(ConstantVelocity):
    def forecast(self, history: History, **kw) -> Forecast:
        kw["rng"] = np.random.default_rng()  # ignores the caller's generator
        return super().forecast(history, **kw)


def test_the_checker_catches_an_unseeded_predictor() -> None:
    with pytest.raises(ConformanceError, match="same rng seed"):
        check_predictor(Unseeded(name="bad", heading_std_deg=10.0))


def test_calibrated_social_pec_with_joint_noise_conforms() -> None:
    torch.manual_seed(0)
    cfg = SocialPECConfig(
        target_patterns=4,
        target_channels=4,
        context_patterns=4,
        context_channels=4,
        hidden=(8,),
        cov_scale=((2.0, 0.5),) * 12,
        sampled_cov_scale=((1.5, 3.0),),
        noise_corr=0.9,
    )
    check_predictor(SocialPEC(SocialPECNet(cfg).eval()))
