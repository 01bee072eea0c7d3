"""Predictors by name, and the Social-PEC predictor over its shipped weights."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.interfaces import Predictor
from simcrowd.core.laws import FORMS, ErrorLaw
from simcrowd.core.options import Option, check_options
from simcrowd.core.plugins import Plugin, Registry
from simcrowd.core.types import Forecast, History
from simcrowd.prediction.predictors.baselines import ConstantVelocity
from simcrowd.prediction.predictors.checkpoint import read_checkpoint
from simcrowd.prediction.predictors.conformance import ConformanceError, check_predictor
from simcrowd.prediction.predictors.social_pec import (
    INFERENCE,
    PRECISIONS,
    SocialPECNet,
    ego_frames,
    finite_k_factor,
    joint_noise,
    rollout,
    scale_cov,
)
from simcrowd.prediction.predictors.weights import WEIGHT_NAMES as WEIGHT_NAMES  # also importable from here
from simcrowd.prediction.predictors.weights import shipped_weights


@dataclass
class SocialPEC:
    """Social-PEC as a :class:`Predictor`: autoregressive rollout of the whole scene.

    With ``n_samples = 0`` the forecast is the mean rollout, its covariance the running sum of each
    step's predicted covariance (one-step errors taken as independent). With K samples it is the
    moment-matched Gaussian of K sampled rollouts, which keep the samples.

    Both covariances then go through the checkpoint's calibration, fitted on the validation split
    (``SocialPECConfig.cov_scale`` and ``sampled_cov_scale``; see ``evaluation.fit_cov_calibration``):
    per step, their standard deviations along and across the pedestrian's heading are multiplied by
    the fitted scales, the sampled one also by ``sqrt(finite_k_factor(K))``. Means and samples are
    the model's own; a checkpoint without calibration gives the raw covariances. With
    ``SocialPECConfig.noise_corr`` the samples' noise is correlated across nearby pedestrians who walk
    alike (``joint_noise``).

    Someone who came into view within the observed window is walked backward at their first
    observed velocity (``History.walked_in``): the model was trained on complete tracks, and a
    stand-then-walk track reads as someone starting off, slowly. Someone observed once has no
    velocity yet: the model reads them as standing, and its covariance says so with confidence (a
    standard deviation of 7-17 cm a second ahead, while they walk 1.3 m/s). Their covariance gets
    ``(newcomer_speed_std_m_s * t)^2`` per axis added, the spread of an unknown velocity: 1.0 m/s,
    about the per-axis RMS velocity of the ETH/UCY training splits' people over their first 0.4 s.
    A full observed window, as in the evaluation protocol, is untouched.

    ``law`` names the error law each forecast carries (``core.laws.FORMS``): the Gaussian, or the
    checkpoint's Student-t or conformal law of the form asked for (deterministic or sampled), fitted
    on the validation split with the calibration.
    """

    net: SocialPECNet
    name: str = "social-pec"
    info: dict[str, Any] = field(default_factory=dict)
    newcomer_speed_std_m_s: float = 1.0
    law: str = "gaussian"

    def __post_init__(self) -> None:
        if self.law not in FORMS:
            raise UnknownNameError("error law", self.law, FORMS)
        missing = [f for f in ("deterministic", "sampled") if self.net.config.law(f, self.law) is None]
        if missing:
            raise ConfigError(
                f"{self.name}: law {self.law!r}: this checkpoint has no {self.law} law of the {missing[0]} "
                "forecast; fit it with `simcrowd predict calibrate --laws-only`"
            )

    def error_law(self, sampled: bool) -> ErrorLaw:
        """The law the forecasts carry, of the sampled or the deterministic form."""
        law = self.net.config.law("sampled" if sampled else "deterministic", self.law)
        assert law is not None  # __post_init__ refused a checkpoint without it
        return law

    @classmethod
    def load(
        cls,
        weights: str | os.PathLike[str] | None = None,
        *,
        fold: str = "all",
        precision: str = "fp32",
        law: str = "gaussian",
        inference: str = "eager",
    ) -> SocialPEC:
        """From a checkpoint file, or the shipped weights of ``fold`` when ``weights`` is None.

        ``precision='bf16'`` runs the encoders' convolutions in bfloat16 (faster, see ``Encoder``),
        'bf16-samples' only those of sampled forecasts (``SocialPECNet.set_precision``);
        ``inference='compiled'`` runs them as compiled kernels (see ``SocialPECNet.set_inference``).
        """
        net, info = read_checkpoint(weights if weights is not None else shipped_weights(fold))
        return cls(net.set_precision(precision).set_inference(inference), info=info, law=law)

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,
    ) -> Forecast:
        if history.n_peds == 0:
            samples = np.zeros((0, n_samples, horizon, 2)) if n_samples else None
            return Forecast(np.zeros((0, horizon, 2)), np.zeros((0, horizon, 2, 2)), samples, history.dt_s)
        if history.positions.shape[1] < self.net.config.obs_len:
            need, found = self.net.config.obs_len, history.positions.shape[1]
            raise ConfigError(f"{self.name}: needs {need} observed steps, found {found}")
        cfg = self.net.config
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        filled = history.walked_in()
        hist = torch.from_numpy(filled).float()
        noise = None
        if n_samples and cfg.noise_corr:  # the normals rollout would draw, correlated across people
            g = np.zeros(history.n_peds, np.int64) if groups is None else groups
            eps = torch.randn(n_samples, horizon, history.n_peds, 2, generator=gen)
            noise = joint_noise(eps, filled, g, cfg, history.dt_s)
        paths, step_cov = rollout(
            self.net, hist, horizon=horizon, n_samples=n_samples, groups=groups, noise=noise, generator=gen
        )
        scale = np.asarray(cfg.sampled_cov_scale if n_samples else cfg.cov_scale, dtype=np.float64)
        rot = np.zeros((0, 2, 2))
        if len(scale):  # the ego frame of each pedestrian at its last observed step, as the rollout's
            rot = ego_frames(hist[:, -cfg.obs_len :], cfg.still_m)[1].double().numpy()
        if n_samples:
            fc = Forecast.from_samples(paths.permute(1, 0, 2, 3).double().numpy(), history.dt_s)
            cov = fc.cov
            if len(scale):
                cov = scale_cov(cov, rot, scale * math.sqrt(finite_k_factor(n_samples)))
            return Forecast(
                fc.mean, self._newcomers(history, cov), fc.samples, history.dt_s, self.error_law(True)
            )
        cov = step_cov[0].cumsum(1).double().numpy()
        cov = 0.5 * (cov + cov.swapaxes(-1, -2))  # exactly symmetric despite float32 rotations
        cov = self._newcomers(history, scale_cov(cov, rot, scale))
        return Forecast(paths[0].double().numpy(), cov, None, history.dt_s, self.error_law(False))

    def _newcomers(self, history: History, cov: np.ndarray) -> np.ndarray:
        """``cov (M, H, 2, 2)`` with an unknown velocity's spread added for those observed once."""
        once = history.mask.sum(axis=1) == 1
        if not once.any() or self.newcomer_speed_std_m_s == 0:
            return cov
        t = history.dt_s * np.arange(1, cov.shape[1] + 1)
        cov = cov.copy()
        cov[once] += (self.newcomer_speed_std_m_s * t)[:, None, None] ** 2 * np.eye(2)
        return cov


# Social-PEC by the error law its forecasts carry: one name per law, so every place a predictor name
# goes (the command line, studies, Ray workers) can pick one.
SOCIAL_PEC_LAWS = {"social-pec": "gaussian", "social-pec-t": "student_t", "social-pec-conformal": "conformal"}


def _social_pec(law: str, name: str) -> Callable[..., SocialPEC]:
    def load(**kw: Any) -> SocialPEC:
        pred = SocialPEC.load(**kw, law=law)
        pred.name = name
        return pred

    return load


# The one registry of predictors: simcrowd's own below, then register_predictor's, the installed
# packages' entry points (group "simcrowd.predictors") and package.module:attr (simcrowd/core/plugins.py).
# A factory is called with its options only; "oracle" is the runner's (it reads the episode's future).
REGISTRY = Registry("predictor", "simcrowd.predictors", reserved=("name",), extra=("oracle",))
_BUILTIN: tuple[tuple[str, Callable[..., Predictor], dict[str, Option]], ...] = (
    *(
        (
            _name,
            _social_pec(_law, _name),
            {
                "weights": Option(str, what="a checkpoint path"),
                "fold": Option(str, choices=WEIGHT_NAMES),
                "precision": Option(str, choices=tuple(PRECISIONS)),
                "inference": Option(str, choices=INFERENCE),
            },
        )
        for _name, _law in SOCIAL_PEC_LAWS.items()
    ),
    ("cv", lambda: ConstantVelocity(), {}),
    ("cv-heading", lambda: ConstantVelocity(name="cv-heading", heading_std_deg=25.0), {}),
    ("cv-speed", lambda: ConstantVelocity(name="cv-speed", heading_std_deg=25.0, speed_std=0.3), {}),
)
for _name, _factory, _options in _BUILTIN:
    REGISTRY.register(_name, _factory, options=_options, origin="builtin", identity=f"simcrowd {_name}")

# Read-only views of the registry (name -> factory, name -> options), as planners' PLANNERS / OPTIONS.
PREDICTORS: Mapping[str, Callable[..., Predictor]] = REGISTRY.mapping()
PREDICTOR_OPTIONS: Mapping[str, dict[str, Option]] = REGISTRY.options_mapping()


def register_predictor(
    name: str,
    factory: Callable[..., Predictor],
    *,
    options: Mapping[str, Option] | type | None = None,
    replace: bool = False,
) -> None:
    """Make ``factory`` the predictor ``name`` everywhere a predictor name goes (``simcrowd run
    --predictor``, ``simcrowd predict evaluate``, studies, the Gymnasium env's ``predictor=``). It
    is called as ``factory(**options)``; ``options`` as for ``register_planner``."""
    REGISTRY.register(name, factory, options=options, replace=replace)


def predictor_plugin(name: str, also: tuple[str, ...] = ()) -> Plugin:
    """The registry's entry for ``name`` (a registered name, an installed one, or module:attr);
    ``also``: other names valid where it is asked, for an unknown name's hint (the oracle)."""
    return REGISTRY.get(name, also)


_CHECKED: set[tuple[str, str]] = set()  # plugin configurations that passed check_predictor here


def make_predictor(name: str, **kwargs: Any) -> Predictor:
    """A registered predictor by name, e.g. ``make_predictor('social-pec', fold='eth')``; an unknown
    or malformed keyword is one ConfigError line naming it. A plugin's predictor is checked
    (``check_predictor``) the first time it is made in a process: a refusal names the check."""
    plugin = REGISTRY.get(name)
    given = {k: os.fspath(v) if isinstance(v, os.PathLike) else v for k, v in kwargs.items()}
    check_options(plugin.options, given, owner=name, noun="predictor")
    predictor: Predictor = plugin.factory(**kwargs)
    key = (name, repr(sorted(given.items())))
    if not plugin.builtin and key not in _CHECKED:
        try:
            check_predictor(plugin.factory(**kwargs))  # an instance of its own: the check draws from it
        except ConformanceError as e:
            raise ConformanceError(
                f"predictor {name!r} ({plugin.identity}) fails check_predictor: {e}"
            ) from None
        _CHECKED.add(key)
    return predictor
