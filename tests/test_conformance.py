import numpy as np
import pytest

from simcrowd.predictors.baselines import ConstantVelocity
from simcrowd.predictors.conformance import ConformanceError, check_predictor
from simcrowd.predictors.registry import PREDICTORS, make_predictor
from simcrowd.types import Forecast, History


@pytest.mark.parametrize("name", sorted(PREDICTORS))
def test_every_registered_predictor_conforms(name: str) -> None:
    check_predictor(make_predictor(name))


class Unseeded(ConstantVelocity):
    def forecast(self, history: History, **kw) -> Forecast:  # type: ignore[override]
        kw["rng"] = np.random.default_rng()  # ignores the caller's generator
        return super().forecast(history, **kw)


def test_the_checker_catches_an_unseeded_predictor() -> None:
    with pytest.raises(ConformanceError, match="same rng seed"):
        check_predictor(Unseeded(name="bad", heading_std_deg=10.0))
