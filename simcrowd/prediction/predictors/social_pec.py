"""Social-PEC (Zhao & Oh, RA-L 2021): a temporal CNN over the Pattern Extraction Convolution.

Choices where the paper is open, each fixed here:

- PEC scale: ``psi[t, j] = -exp(s_j) * log(sum_k ||phi[t+k] - P[j, k]||_eps) + b_j``. The negative
  scale makes "closer to pattern j" mean "larger"; distances are smoothed at ``eps`` (1 mm),
  ``||v||_eps = sqrt(||v||^2 + eps^2)``, so the log stays finite where a track lies on a pattern.
- Pooling is ceil-mode max pooling (kernel 2, stride 2), which gives the paper's ``(160, 3)``
  context output for 8 observed steps.
- Context pooling is the element-wise max over the encoded neighbours (paper eq. 8). With no
  neighbour the pooled vector is all -1: the lower bound of tanh and so the identity of the max, so a
  lone pedestrian and one whose neighbours all encode to -1 look the same.
- Frames: each target is encoded in its own egocentric frame, origin at its last observed
  position, +x along its last displacement longer than ``still_m``; if it stood still for the whole
  history, the world frame's axes. Neighbours are expressed in the target's frame.
- Output: ``(mu_x, mu_y, a, b, c)`` of the next position in that frame (optionally as an offset from
  the constant-velocity step, ``residual_cv``), ``sigma = exp(a), exp(b)``
  standard deviations and ``rho = tanh(c)``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.laws import GAUSSIAN, ErrorLaw


@dataclass(frozen=True)
class SocialPECConfig:
    """Model sizes; the defaults are the paper's."""

    obs_len: int = 8
    kernel: int = 2
    target_patterns: int = 50
    target_channels: int = 80
    context_patterns: int = 100
    context_channels: int = 160
    hidden: tuple[int, ...] = (300, 120, 80)
    # None: every other pedestrian is context (paper); a number: only those this close (metres)
    # at the last observed step.
    context_radius_m: float | None = None
    eps_m: float = 1e-3
    still_m: float = 0.01
    # Floor of the predicted standard deviations. The annotations are piecewise linear, so on
    # many samples the next step is exactly the constant-velocity one and the NLL rewards
    # ever-smaller sigmas; a floor near the annotation precision keeps the loss bounded.
    min_sigma_m: float = 0.0025
    # Multiplies the predicted standard deviations when sampling and in the forecast covariances.
    # One-step training fits each step's noise, not how a 12-step rollout spreads; the training
    # run picks this on the validation split (1.0 is the model as trained).
    sample_scale: float = 1.0
    # True: the head predicts the offset from the constant-velocity step (the target's last
    # displacement) rather than the next position itself. Not in the paper (False is its model):
    # one-step training leaves small speed biases that compound over a 12-step rollout, and
    # "keep walking" as the zero of the head removes them.
    residual_cv: bool = False
    # Post-hoc covariance calibration, fitted on the validation split (``simcrowd predict calibrate``,
    # ``evaluation.fit_cov_calibration``): per prediction step, multipliers of the standard deviation
    # along and across the pedestrian's heading at its last observed step (its ego frame).
    # ``cov_scale`` calibrates the deterministic forecast (the running sum of step covariances),
    # ``sampled_cov_scale`` the moment-matched Gaussian of the samples as K -> infinity (the predictor
    # multiplies in the finite-K factor of its K, ``finite_k_factor``). Steps past the last row use
    # the last row; empty is the identity (checkpoints from before the calibration).
    cov_scale: tuple[tuple[float, float], ...] = ()
    sampled_cov_scale: tuple[tuple[float, float], ...] = ()
    # Error laws around the calibrated Gaussians, fitted on the same validation windows
    # (``evaluation.fit_error_laws``): ``(form, law)`` pairs, form ``"deterministic"`` or ``"sampled"``,
    # the law Student-t or conformal (``simcrowd.core.laws``). ``mixture_spread_m``: per step, the
    # spread of each sample in the K-sample mixture. Empty: fitted by no one yet.
    error_laws: tuple[tuple[str, ErrorLaw], ...] = ()
    mixture_spread_m: tuple[float, ...] = ()
    # Joint sampling noise (not in the paper; 0 is its independent noise per pedestrian): the standard
    # normals behind each pedestrian's sampled steps are correlated across the pedestrians of a scene,
    # ``corr(i, j) = noise_corr * exp(-|p_i - p_j|^2 / (2 noise_corr_m^2) - |v_i - v_j|^2 /
    # (2 noise_corr_mps^2))`` from their last observed positions and velocities (``joint_noise``).
    # People who walk together draw nearly the same deviation, so their samples do not walk into each
    # other; each pedestrian's own noise stays standard normal. Only the predictor's sampled forecasts
    # use it, not ``rollout`` itself (the simulated crowd draws its own noise).
    noise_corr: float = 0.0
    noise_corr_m: float = 1.0
    noise_corr_mps: float = 0.3

    def __post_init__(self) -> None:
        for f in (
            "obs_len",
            "kernel",
            "target_patterns",
            "target_channels",
            "context_patterns",
            "context_channels",
        ):
            v = getattr(self, f)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"SocialPECConfig.{f}: expected a positive integer, found {v!r}")
        if self.encoded_len < 1:
            raise ConfigError(
                f"SocialPECConfig: obs_len {self.obs_len} is too short for kernel {self.kernel}"
            )
        if not self.sample_scale > 0:
            raise ConfigError(f"SocialPECConfig.sample_scale: expected > 0, found {self.sample_scale}")
        if not 0 < self.min_sigma_m < 1:
            raise ConfigError(f"SocialPECConfig.min_sigma_m: expected in (0, 1) m, found {self.min_sigma_m}")
        if self.context_radius_m is not None and not self.context_radius_m > 0:
            raise ConfigError(
                f"SocialPECConfig.context_radius_m: expected > 0 or None, found {self.context_radius_m}"
            )
        if not 0 <= self.noise_corr < 1:
            raise ConfigError(f"SocialPECConfig.noise_corr: expected in [0, 1), found {self.noise_corr}")
        if not (self.noise_corr_m > 0 and self.noise_corr_mps > 0):
            raise ConfigError(
                "SocialPECConfig.noise_corr_m, noise_corr_mps: expected > 0, "
                f"found {self.noise_corr_m}, {self.noise_corr_mps}"
            )
        for f in ("cov_scale", "sampled_cov_scale"):
            rows = getattr(self, f)
            if not all(
                len(r) == 2 and all(isinstance(v, float) and math.isfinite(v) and v > 0 for v in r)
                for r in rows
            ):
                raise ConfigError(
                    f"SocialPECConfig.{f}: expected rows of two positive floats "
                    f"(along, across the heading) per step, found {rows!r}"
                )

        for form, law in self.error_laws:
            if form not in ("deterministic", "sampled") or not isinstance(law, ErrorLaw):
                raise ConfigError(
                    f"SocialPECConfig.error_laws: expected (form, ErrorLaw) pairs, form 'deterministic' or "
                    f"'sampled', found {form!r}"
                )
        if not all(math.isfinite(v) and v > 0 for v in self.mixture_spread_m):
            raise ConfigError(
                f"SocialPECConfig.mixture_spread_m: expected positive values, found {self.mixture_spread_m!r}"
            )

    def law(self, form: str, name: str) -> ErrorLaw | None:
        """The fitted law ``name`` (``core.laws.FORMS``) of forecast form ``form``: the Gaussian
        always, the others once fitted (else None)."""
        if name == "gaussian":
            return GAUSSIAN
        return next((law for f, law in self.error_laws if f == form and law.form == name), None)

    @property
    def encoded_len(self) -> int:
        """Time length after PEC, pooling and convolution (3 for the paper's sizes)."""
        t = self.obs_len - self.kernel + 1
        t = -(-t // 2)  # ceil-mode pooling
        return t - self.kernel + 1

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        d["error_laws"] = [[form, law.to_dict()] for form, law in self.error_laws]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, where: str = "config") -> SocialPECConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"{where}: unknown model key(s) {sorted(unknown)} (valid: {sorted(names)})")
        d = dict(d)
        if "hidden" in d:
            d["hidden"] = tuple(d["hidden"])
        for f in ("cov_scale", "sampled_cov_scale"):
            if f in d:
                try:
                    d[f] = tuple((float(a), float(b)) for a, b in d[f])
                except (TypeError, ValueError):
                    raise ConfigError(
                        f"{where}: {f}: expected rows of two numbers per step, found {d[f]!r}"
                    ) from None
        if "error_laws" in d:
            try:
                d["error_laws"] = tuple(
                    (str(form), ErrorLaw.from_dict(law, where=f"{where}: error_laws"))
                    for form, law in d["error_laws"]
                )
            except (TypeError, ValueError):
                raise ConfigError(f"{where}: error_laws: expected [form, law] pairs") from None
        if "mixture_spread_m" in d:
            d["mixture_spread_m"] = tuple(float(v) for v in d["mixture_spread_m"])
        return cls(**d)

    def uncalibrated(self) -> SocialPECConfig:
        """This configuration without the covariance calibration (the raw model's Gaussians)."""
        return dataclasses.replace(
            self, cov_scale=(), sampled_cov_scale=(), error_laws=(), mixture_spread_m=()
        )


# Named configurations: the paper's model, and this project's improvement of it (see the README).
MODEL_CONFIGS: dict[str, SocialPECConfig] = {
    "paper": SocialPECConfig(),
    "residual-r4": SocialPECConfig(residual_cv=True, min_sigma_m=0.01, context_radius_m=4.0),
}


class PEC(nn.Module):
    """Pattern Extraction Convolution: ``(B, T, 2) -> (B, T - L + 1, N)``.

    Distances come from matrix products, ``|x|^2 - 2 x.p + |p|^2``, and are smoothed as
    ``sqrt(d^2 + eps^2)``: the operator stays differentiable where a track lies on a pattern and no
    per-pattern broadcast tensor is built (about 5x faster on CPU than the broadcast form).
    """

    def __init__(self, n_patterns: int, length: int, eps_m: float) -> None:
        super().__init__()
        self.patterns = nn.Parameter(torch.randn(n_patterns, length, 2))
        self.log_scale = nn.Parameter(torch.zeros(n_patterns))
        self.bias = nn.Parameter(torch.zeros(n_patterns))
        self.eps_m = eps_m

    def _distance_weights(self) -> Tensor:
        """The ``(4, L * N)`` right-hand side of the distance product; kept between calls while the
        patterns are unchanged and no gradient is asked for (a forecast asks for it 12 times)."""
        # Kept with the patterns tensor (a replaced parameter is another object), its version
        # counter (bumped by every in-place change: an optimiser step, load_state_dict) and its
        # storage (new on `.data =`, `.double()`, `.to()`, which leave the counter alone; the
        # cache holds a view of the old storage, so its address cannot come back). Patterns made
        # in inference mode have no counter, so they are never kept. The counter, ``Tensor._version``,
        # is private to torch: tests/test_private_apis.py checks that it still moves on each change.
        pat = self.patterns
        if torch.is_grad_enabled() or pat.is_inference():
            return self._compute_distance_weights()
        cached = self.__dict__.get("_w_cache")
        if cached is not None:
            p0, v0, view0, e0, w0 = cached
            if p0 is pat and v0 == pat._version and view0.data_ptr() == pat.data_ptr() and e0 == self.eps_m:
                return w0
        w = self._compute_distance_weights()
        self.__dict__["_w_cache"] = (pat, pat._version, pat.detach(), self.eps_m, w)
        return w

    def _compute_distance_weights(self) -> Tensor:
        n, length, _ = self.patterns.shape
        p = self.patterns.transpose(0, 1).reshape(length * n, 2)  # row k * N + n is P[n, k]
        return torch.cat([-2 * p.T, p.new_ones(1, length * n), p.square().sum(1)[None] + self.eps_m**2])

    def summed_distances(self, phi: Tensor) -> Tensor:
        """``sum_k ||phi[b, t+k] - P[n, k]||_eps``, shape (B, T - L + 1, N)."""
        n, length, _ = self.patterns.shape
        b, t, _ = phi.shape
        t_out = t - length + 1
        eps2 = self.eps_m**2
        # Features (x, |x|^2, 1) against rows (-2 p, 1, |p|^2 + eps^2) give |x - p|^2 + eps^2, for
        # every step and every (k, n) in one matrix product.
        w = self._distance_weights()
        a = torch.cat([phi, phi.square().sum(-1, keepdim=True), torch.ones_like(phi[..., :1])], -1)
        # The clamp only catches float cancellation; in exact arithmetic a @ w >= eps^2.
        d = torch.mm(a.view(b * t, 4), w).clamp_min_(eps2).sqrt_().view(b, t, length * n)
        total = d[:, :t_out, :n]
        for k in range(1, length):
            total = total + d[:, k : k + t_out, k * n : (k + 1) * n]
        return total

    def activation(self, total: Tensor) -> Tensor:
        """``psi = -exp(s) * log(total) + b``, per pattern."""
        return torch.addcmul(self.bias, torch.log(total), -self.log_scale.exp())

    def forward(self, phi: Tensor) -> Tensor:
        return self.activation(self.summed_distances(phi))


class Encoder(nn.Module):
    """PEC -> tanh -> max pool -> conv1d -> tanh, flattened: ``(B, T, 2) -> (B, T_enc * C)``.

    tanh and the PEC's ``-exp(s) log(.)`` are monotonic, so max-pooling the activations equals
    min-pooling the summed distances before them: the same function with the log and tanh taken on
    half the elements. The convolution is a matrix product over the stacked ``kernel`` neighbouring
    steps (``nn.Conv1d``'s function in the (B, T, N) layout the PEC produces, with no transposes).

    ``conv_dtype = torch.bfloat16`` runs that product in bfloat16 (inference only): the CPU's bf16
    matrix units do it several times faster, and 12-step forecasts move by about a millimetre
    (``SocialPECNet.set_precision`` picks it per forecast form).

    ``activate=False`` returns the convolution's output before its tanh, for a caller that max-pools
    first: tanh is monotonic, so pooling then tanh is the same function, bit for bit, on fewer
    elements (``SocialPECNet.forward`` in inference).
    """

    def __init__(self, n_patterns: int, channels: int, kernel: int, eps_m: float) -> None:
        super().__init__()
        self.pec = PEC(n_patterns, kernel, eps_m)
        self.conv = nn.Linear(kernel * n_patterns, channels)
        self.kernel = kernel

    def fused_args(self) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, float, int]:
        """``encode_fused``'s arguments between the track and ``activate``: this encoder's weights."""
        pec = self.pec
        w, neg_scale = pec._distance_weights(), -pec.log_scale.exp()
        return w, pec.bias, neg_scale, self.conv.weight, self.conv.bias, pec.eps_m**2, self.kernel

    def fused(self, phi: Tensor, *, activate: bool, conv_dtype: torch.dtype = torch.float32) -> Tensor:
        """``forward`` in inference, as one compiled kernel (``SocialPECNet.set_inference``)."""
        return compiled_encode()(phi, *self.fused_args(), activate, conv_dtype)

    def forward(
        self, phi: Tensor, *, activate: bool = True, conv_dtype: torch.dtype = torch.float32
    ) -> Tensor:
        d = self.pec.summed_distances(phi)  # (B, T', N)
        t = d.shape[1]
        pooled = torch.minimum(d[:, 0 : t - 1 : 2], d[:, 1:t:2])  # pairs (0, 1), (2, 3), ...
        if t % 2:  # ceil mode: the last step is a window of its own
            pooled = torch.cat([pooled, d[:, t - 1 :]], 1)
        x = torch.tanh(self.pec.activation(pooled)).to(conv_dtype)  # (B, T'', N)
        t_enc = x.shape[1] - self.kernel + 1
        x = torch.cat([x[:, k : k + t_enc] for k in range(self.kernel)], -1)
        if conv_dtype == torch.float32:
            y = self.conv(x)
        else:
            y = torch.nn.functional.linear(x, self.conv.weight.to(conv_dtype)).float() + self.conv.bias
        return torch.tanh(y).flatten(1) if activate else y.flatten(1)


def fast_tanh(x: Tensor) -> Tensor:
    """``tanh(x)`` as ``2 sigmoid(2x) - 1``: within 2e-7 of it, and several times faster on CPU, where
    torch's float32 tanh (Sleef's 1-ulp one) costs about 5 ns an element against sigmoid's 1.4."""
    return torch.sigmoid(2 * x) * 2 - 1


def encode_fused(
    phi: Tensor,
    w: Tensor,
    bias: Tensor,
    neg_scale: Tensor,
    conv_w: Tensor,
    conv_b: Tensor,
    eps2: float,
    length: int,
    activate: bool,
    conv_dtype: torch.dtype = torch.float32,
) -> Tensor:
    """``Encoder.forward`` as one function of its parameters, for ``torch.compile``: every step from
    the track to the convolution's input fuses into one loop (eager runs a product of inner size 4
    and eight passes over a (B, T, L * N) tensor), and the tanh is ``fast_tanh``. The convolution
    stays a BLAS call. ``w`` is ``PEC._distance_weights``: its rows (-2 p_x, -2 p_y, 1, |p|^2 + eps^2)
    make the same squared distances as its product, element by element. ``conv_dtype`` as in
    ``Encoder``."""
    t = phi.shape[1]
    n = bias.shape[0]
    xx = phi.square().sum(-1, keepdim=True)
    d = (phi[..., 0:1] * w[0] + phi[..., 1:2] * w[1] + xx + w[3]).clamp_min(eps2).sqrt()
    t_out = t - length + 1
    total = d[:, :t_out, :n]
    for k in range(1, length):
        total = total + d[:, k : k + t_out, k * n : (k + 1) * n]
    tp = total.shape[1]
    pooled = torch.minimum(total[:, 0 : tp - 1 : 2], total[:, 1:tp:2])
    if tp % 2:
        pooled = torch.cat([pooled, total[:, tp - 1 :]], 1)
    x = fast_tanh(torch.addcmul(bias, torch.log(pooled), neg_scale))
    t_enc = x.shape[1] - length + 1
    x = torch.cat([x[:, k : k + t_enc] for k in range(length)], -1)
    if conv_dtype == torch.float32:
        y = torch.nn.functional.linear(x, conv_w, conv_b)
    else:
        y = torch.nn.functional.linear(x.to(conv_dtype), conv_w.to(conv_dtype)).float() + conv_b
    return (fast_tanh(y) if activate else y).flatten(1)


@functools.cache
def compiled_encode() -> Callable[..., Tensor]:
    """``encode_fused`` compiled once per process, for any batch size (``dynamic=True``)."""
    # One kernel per (activate, conv_dtype) and torch thread count (a forked evaluation worker runs
    # one): past torch's default of 8 per function the rest would silently run eager.
    torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 32)
    return torch.compile(encode_fused, dynamic=True)


# Inference backends of ``SocialPECNet.set_inference``.
INFERENCE = ("eager", "compiled")
# ``SocialPECNet.set_precision``'s names: the encoders' convolution dtype in the deterministic and in
# the sampled forecasts. "bf16-samples" keeps the deterministic forecast fp32's to the bit and runs
# the twenty-fold costlier sampled rollouts on the bf16 matrix units, where the samples only need to
# match fp32's in distribution (bench/evaluation_speed.py).
PRECISIONS = {
    "fp32": (torch.float32, torch.float32),
    "bf16": (torch.bfloat16, torch.bfloat16),
    "bf16-samples": (torch.float32, torch.bfloat16),
}


def check_inference(inference: str, precision: str) -> None:
    """Refuse an unknown inference backend or precision."""
    if inference not in INFERENCE:
        raise UnknownNameError("inference", inference, INFERENCE)
    if precision not in PRECISIONS:
        raise UnknownNameError("precision", precision, PRECISIONS)


# Pairs per context-encoder call. Training's gradient sums depend on the chunks, so its size is
# fixed with the shipped weights; inference's floats do not (each pair is encoded alone and the max
# over neighbours is exact), and smaller chunks keep its temporaries nearer the cache: 20 sampled
# forecasts about 8 % faster at 512 than at 1024.
CONTEXT_CHUNK = 1024
INFERENCE_CHUNK = 512


class SocialPECNet(nn.Module):
    """One-step Social-PEC: target and its neighbours (in the target's frame) -> 5 Gaussian params."""

    def __init__(self, config: SocialPECConfig | None = None) -> None:
        super().__init__()
        c = self.config = config or SocialPECConfig()
        self.target_enc = Encoder(c.target_patterns, c.target_channels, c.kernel, c.eps_m)
        self.context_enc = Encoder(c.context_patterns, c.context_channels, c.kernel, c.eps_m)
        self.context_dim = c.context_channels * c.encoded_len
        layers: list[nn.Module] = []
        width = c.target_channels * c.encoded_len + self.context_dim
        for h in c.hidden:
            layers += [nn.Linear(width, h), nn.LeakyReLU()]
            width = h
        last = nn.Linear(width, 5)
        if c.residual_cv:  # start exactly at constant velocity with unit sigmas
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
        self.head = nn.Sequential(*layers, last)
        self.inference = "eager"
        self.precision = "fp32"

    def set_inference(self, inference: str) -> SocialPECNet:
        """'eager' (torch's kernels, op by op: the floats every other host gets) or 'compiled' (the
        encoders as one ``torch.compile`` kernel each, ``encode_fused``: about 1.5x faster on CPU,
        forecasts within about 1e-4 m of eager, as close as eager's own rounding; needs a C++
        compiler, and compiles for about 20 s on first use in a process, or a few with torch's
        cache warm). Compiling happens here, so a machine that cannot is refused in one line
        before any work."""
        check_inference(inference, self.precision)
        if inference == "compiled":
            probe = torch.zeros(2, self.config.obs_len, 2)
            try:  # torch's compiler warns of its own deprecations, nothing a user can act on
                with torch.inference_mode(), warnings.catch_warnings():
                    warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.")
                    for dt in set(PRECISIONS[self.precision]):
                        self.target_enc.fused(probe, activate=True, conv_dtype=dt)
                        self.context_enc.fused(probe, activate=False, conv_dtype=dt)
            except Exception as e:  # the compiler's own errors have no common base class
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise ConfigError(
                    f"inference 'compiled': torch.compile failed here ({first}); use 'eager'"
                ) from None
        self.inference = inference
        return self

    def set_precision(self, precision: str) -> SocialPECNet:
        """The encoders' convolutions (``PRECISIONS``): 'fp32' (as trained), 'bf16' (bfloat16, for
        inference) or 'bf16-samples' (fp32 in deterministic forecasts, bf16 in sampled ones)."""
        check_inference(self.inference, precision)
        if precision != "fp32" and self.training:
            raise ConfigError(f"{precision} precision is for inference; call .eval() first")
        self.precision = precision
        return self.set_inference(self.inference)  # compiled kernels for its dtypes, checked here

    def forward(self, target: Tensor, context: Tensor, owner: Tensor, *, sampled: bool = False) -> Tensor:
        """``target (B, T, 2)``, ``context (Q, T, 2)`` with ``owner (Q,)`` its target -> ``(B, 5)``;
        ``sampled``: a step of a sampled rollout (its convolutions in the precision's sampled dtype)."""
        fused = self.inference == "compiled" and not self.training
        dt = PRECISIONS[self.precision][sampled]
        h_target = (
            self.target_enc.fused(target, activate=True, conv_dtype=dt)
            if fused
            else self.target_enc(target, conv_dtype=dt)
        )
        # In inference the pairs are max-pooled before the context encoder's last tanh (monotonic:
        # the same function, one tanh per target instead of one per pair); tanh(-inf) = -1 is the
        # pooled value of a target without neighbours, as in training.
        fast = not self.training
        pooled = target.new_full((target.shape[0], self.context_dim), -math.inf if fast else -1.0)
        chunk = INFERENCE_CHUNK if fast else CONTEXT_CHUNK
        for a in range(0, context.shape[0], chunk):
            part = context[a : a + chunk]
            h_ctx = (
                self.context_enc.fused(part, activate=False, conv_dtype=dt)
                if fused
                else self.context_enc(part, activate=not fast, conv_dtype=dt)
            )
            idx = owner[a : a + chunk, None].expand(-1, self.context_dim)
            pooled = self._pool(pooled, idx, h_ctx)
        if fast:
            pooled = fast_tanh(pooled) if fused else torch.tanh(pooled)
        out = self.head(torch.cat([h_target, pooled], dim=1))
        if self.config.residual_cv:
            cv_step = target[:, -1] - target[:, -2]
            out = torch.cat([out[:, :2] + cv_step, out[:, 2:]], dim=1)
        return out

    def _pool(self, pooled: Tensor, idx: Tensor, h_ctx: Tensor) -> Tensor:
        """``pooled`` with the chunk's encoded pairs ``h_ctx`` max-pooled into their targets' rows
        ``idx``. In inference in place: the out-of-place form copies all of ``pooled`` for every
        chunk, which dominates sampled forecasts of dense scenes, and a max is exact either way.
        Training keeps the out-of-place form, which autograd records."""
        if not self.training:
            return pooled.scatter_reduce_(0, idx, h_ctx, "amax", include_self=True)
        return pooled.scatter_reduce(0, idx, h_ctx, "amax", include_self=True)


# --- Gaussian head --------------------------------------------------------------------------------

MAX_LOG_SIGMA = 3.0  # 20 m: keeps an untrained or diverging head finite


def split_params(out: Tensor, min_sigma_m: float = 0.0025) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``(B, 5)`` -> ``mu (B, 2)``, ``sigma_x (B,)``, ``sigma_y (B,)``, ``rho (B,)``."""
    log_s = out[:, 2:4].clamp(math.log(min_sigma_m), MAX_LOG_SIGMA)
    rho = torch.tanh(out[:, 4]) * 0.999
    return out[:, :2], log_s[:, 0].exp(), log_s[:, 1].exp(), rho


def gaussian_nll_loss(out: Tensor, y: Tensor, min_sigma_m: float = 0.0025) -> Tensor:
    """The training loss: bivariate Gaussian negative log-likelihood of ``y (B, 2)`` under the
    network's parameters ``out (B, 5)``, nats, shape (B,). (Forecasts, as mean and covariance, are
    scored by ``forecast_scores.gaussian_nll``.)"""
    mu, sx, sy, rho = split_params(out, min_sigma_m)
    dx, dy = (y[:, 0] - mu[:, 0]) / sx, (y[:, 1] - mu[:, 1]) / sy
    one_m = 1 - rho.square()
    z = (dx.square() + dy.square() - 2 * rho * dx * dy) / one_m
    return 0.5 * z + torch.log(2 * torch.pi * sx * sy * one_m.sqrt())


def params_cov(out: Tensor, min_sigma_m: float = 0.0025) -> tuple[Tensor, Tensor, Tensor]:
    """Mean ``(B, 2)``, covariance ``(B, 2, 2)`` and its lower Cholesky factor ``(B, 2, 2)``."""
    mu, sx, sy, rho = split_params(out, min_sigma_m)
    chol = torch.zeros(out.shape[0], 2, 2, dtype=out.dtype)
    chol[:, 0, 0] = sx
    chol[:, 1, 0] = rho * sy
    chol[:, 1, 1] = sy * (1 - rho.square()).sqrt()
    return mu, chol @ chol.transpose(1, 2), chol


# --- Covariance calibration ------------------------------------------------------------------------


def scale_cov(cov: np.ndarray, rot: np.ndarray, scale: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    """Covariances ``cov (M, H, 2, 2)`` (world frame) with their standard deviations multiplied by
    ``scale (H', 2)`` along and across each pedestrian's heading, ``rot (M, 2, 2)`` (world -> ego, see
    :func:`ego_frames`); steps past H' take the last row, an empty ``scale`` returns ``cov`` itself.

    In the ego frame the covariance ``R C R^T`` becomes ``S R C R^T S``, ``S = diag(scale[h])``; in the
    world frame that is ``A C A`` with ``A = R^T S R`` (symmetric). Equal scales are ``s^2 C`` exactly.
    """
    sc = np.asarray(scale, dtype=np.float64).reshape(-1, 2)
    h = cov.shape[1]
    if len(sc) == 0 or h == 0:
        return cov
    sc = np.concatenate([sc, np.repeat(sc[-1:], max(h - len(sc), 0), axis=0)])[:h]
    a = np.einsum("mki,hk,mkj->mhij", rot, sc, rot)  # (M, H, 2, 2)
    out = a @ cov @ a
    return 0.5 * (out + out.swapaxes(-1, -2))


def finite_k_factor(k: int) -> float:
    """Variance factor for the moment-matched Gaussian of ``k`` samples (unbiased covariance): with it,
    the 2-sigma ellipse covers 86.5 % when the truth and the samples come from one Gaussian.

    Hotelling's prediction ellipse (``forecast_scores.expected_sample_coverage``): the ``r^2 = 4``
    ellipse of ``c S`` covers ``1 - (1 + 4 c k / ((k + 1)(k - 1)))^(-(k - 2) / 2)``, so
    ``c = (e^(4 / (k - 2)) - 1) (k + 1)(k - 1) / (4 k)``: 1.24 for k = 20, 1.11 for 40, -> 1 as k grows.
    1 for k < 3, where the sample covariance is singular and no factor helps.
    """
    if k < 3:
        return 1.0
    return math.expm1(4.0 / (k - 2)) * (k + 1) * (k - 1) / (4.0 * k)


# --- Joint sampling noise --------------------------------------------------------------------------


def joint_noise(
    eps: Tensor, hist: np.ndarray, groups: np.ndarray, config: SocialPECConfig, dt_s: float
) -> Tensor:
    """Standard normals ``eps (K, H, M, 2)`` correlated across the pedestrians of each group.

    ``hist (M, T, 2)`` observed positions (T >= 2), ``groups (M,)`` sorted scene labels. Within a
    group, pedestrian i's noise becomes ``sum_j L[i, j] eps_j`` with ``L L^T = C``, ``C`` the kernel of
    ``SocialPECConfig.noise_corr`` (unit diagonal, so each marginal stays standard normal; ``C >=
    (1 - noise_corr) I`` keeps it positive definite). Returns ``eps`` itself when ``noise_corr`` is 0.
    """
    if config.noise_corr == 0 or eps.shape[2] < 2:
        return eps
    p = hist[:, -1].astype(np.float64)
    v = (hist[:, -1] - hist[:, -2]).astype(np.float64) / dt_s
    out = eps.clone()
    starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
    for a, b in zip(starts, np.r_[starts[1:], len(groups)], strict=True):  # one iteration per group
        if b - a < 2:
            continue
        dp = ((p[a:b, None] - p[None, a:b]) ** 2).sum(-1) / (2 * config.noise_corr_m**2)
        dv = ((v[a:b, None] - v[None, a:b]) ** 2).sum(-1) / (2 * config.noise_corr_mps**2)
        c = config.noise_corr * np.exp(-dp - dv)
        np.fill_diagonal(c, 1.0)
        chol = torch.from_numpy(np.linalg.cholesky(c)).to(eps.dtype)
        out[:, :, a:b] = torch.einsum("ij,khjd->khid", chol, eps[:, :, a:b])
    return out


# --- Egocentric frames ----------------------------------------------------------------------------


def ego_frames(hist: Tensor, still_m: float) -> tuple[Tensor, Tensor]:
    """Origin ``(..., 2)`` and rotation ``(..., 2, 2)`` (world -> ego) of tracks ``(..., T, 2)``.

    ``ego = rot @ (x - origin)``; +x is the last displacement longer than ``still_m``.
    """
    disp = hist[..., 1:, :] - hist[..., :-1, :]
    moving = disp.norm(dim=-1) > still_m  # (..., T-1)
    steps = torch.arange(disp.shape[-2], device=hist.device)
    last = torch.where(moving, steps, -1).amax(dim=-1)  # (...,) index of last moving step, -1 none
    heading = disp.gather(-2, last.clamp_min(0)[..., None, None].expand(*last.shape, 1, 2))[..., 0, :]
    heading = torch.where((last >= 0)[..., None], heading, torch.tensor([1.0, 0.0], dtype=hist.dtype))
    c, s = (heading / heading.norm(dim=-1, keepdim=True)).unbind(-1)
    rot = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], -2)
    return hist[..., -1, :], rot


def to_frame(x: Tensor, origin: Tensor, rot: Tensor) -> Tensor:
    """Points ``(B, T, 2)`` into frames ``origin (B, 2)``, ``rot (B, 2, 2)``."""
    return (x - origin[:, None]) @ rot.transpose(1, 2)


# --- Scene rollout (the paper's Algorithm 1) ------------------------------------------------------


def scene_pairs(groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every ordered pair ``(i, j)``, ``i != j``, of pedestrians in the same group.

    ``groups (M,)`` sorted group labels (windows of a batch, or all zeros for one scene).
    """
    if len(groups) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
    sizes = np.diff(np.r_[starts, len(groups)])
    owner, neigh = [], []
    for s, m in zip(starts, sizes, strict=True):  # one iteration per group, not per pedestrian
        i, j = np.nonzero(~np.eye(m, dtype=bool))
        owner.append(i + s)
        neigh.append(j + s)
    return np.concatenate(owner), np.concatenate(neigh)


# Inference mode rather than no_grad: no version counters or view records on the step's many small
# tensors, about a sixth of an in-episode forecast (the same floats).
@torch.inference_mode()
def rollout(
    net: SocialPECNet,
    hist: Tensor,
    *,
    horizon: int,
    n_samples: int,
    groups: np.ndarray | None = None,
    noise: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """Roll Social-PEC forward over whole scenes, every pedestrian as target at every step.

    ``hist (M, T, 2)`` world positions; ``groups (M,)`` sorted labels of independent scenes (None:
    one scene). ``n_samples = 0`` is the deterministic mode (each step's mean); otherwise K samples,
    each step drawn from the predicted Gaussian with ``noise (K, H, M, 2)`` standard normals (drawn
    from ``generator`` when None).

    Returns ``paths (K', M, H, 2)`` (K' = max(K, 1)) and ``step_cov (K', M, H, 2, 2)``, the
    covariance of each step's Gaussian in the world frame.
    """
    cfg = net.config
    m = hist.shape[0]
    k = max(n_samples, 1)
    if groups is None:
        groups = np.zeros(m, np.int64)
    if n_samples and noise is None:
        noise = torch.randn(k, horizon, m, 2, generator=generator)
    owner0, neigh0 = (torch.from_numpy(a) for a in scene_pairs(groups))
    # Pairs of all K sample-scenes at once: sample k's pedestrian i is row k * M + i.
    shift = (torch.arange(k) * m).repeat_interleave(len(owner0))
    owner_all, neigh_all = owner0.repeat(k) + shift, neigh0.repeat(k) + shift
    window = hist[:, -cfg.obs_len :]  # (M, T, 2); (K*M, T, 2) after the first step
    paths, outs, rots = [], [], []
    for h in range(horizon):
        origin, rot = ego_frames(window, cfg.still_m)
        owner, neigh = (owner0, neigh0) if h == 0 else (owner_all, neigh_all)
        if cfg.context_radius_m is not None:
            near = (window[owner, -1] - window[neigh, -1]).norm(dim=-1) <= cfg.context_radius_m
            owner, neigh = owner[near], neigh[near]
        target = to_frame(window, origin, rot)
        context = to_frame(window[neigh], origin[owner], rot[owner])
        out = net(target, context, owner, sampled=n_samples > 0)
        if h == 0 and k > 1:  # every sample starts from the same history: predict once, then branch
            out, origin, rot = (x.repeat(k, *[1] * (x.dim() - 1)) for x in (out, origin, rot))
            window = window.repeat(k, 1, 1)
        if noise is None:
            mu = out[:, :2]
        else:
            mu, _, chol = params_cov(out, cfg.min_sigma_m)
            mu = mu + ((chol * cfg.sample_scale) @ noise[:, h].reshape(-1, 2, 1))[..., 0]
        nxt = origin + (mu[:, None] @ rot)[:, 0]  # rot is orthonormal: ego -> world is rot^T
        paths.append(nxt)
        outs.append(out)
        rots.append(rot)
        window = torch.cat([window[:, 1:], nxt[:, None]], dim=1)
    # The step covariances need nothing from the loop but each step's head output and frame: built
    # once for all steps rather than a dozen small ops per step (a deterministic forecast draws no
    # noise, so its loop never needs them).
    rot = torch.stack(rots, 1).reshape(-1, 2, 2)
    _, cov, _ = params_cov(torch.stack(outs, 1).reshape(-1, 5), cfg.min_sigma_m)
    cov = rot.transpose(1, 2) @ (cov * cfg.sample_scale**2) @ rot
    return torch.stack(paths, 1).reshape(k, m, horizon, 2), cov.reshape(k, m, horizon, 2, 2)


def model_config(name: str) -> SocialPECConfig:
    """A named model configuration (``MODEL_CONFIGS``)."""
    if name not in MODEL_CONFIGS:
        raise UnknownNameError("model configuration", name, MODEL_CONFIGS)
    return MODEL_CONFIGS[name]
