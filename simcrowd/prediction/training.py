"""Training Social-PEC as the paper does: one-step Gaussian NLL, Adam, batches of 64 targets.

A sample is one pedestrian of a 9-frame window (8 observed, 1 target) with every other pedestrian
of the window as context, all in the target's egocentric frame, precomputed once. Model selection
uses the validation split only: after each epoch, the deterministic 12-step rollout ADE + FDE on a
fixed set of validation windows; the best epoch is what gets saved. Last, the sampling scale of the
saved model is chosen on the same validation windows (best-of-20 ADE + FDE), and its covariance
calibration fitted on the validation split (``evaluation.fit_cov_calibration``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.prediction.data import FOLDS, Windows, load_split, subset_windows
from simcrowd.prediction.evaluation import (
    calibrate_sample_scale,
    evaluate_windows,
    fit_cov_calibration,
    fit_error_laws,
)
from simcrowd.prediction.predictors.checkpoint import read_checkpoint, save_checkpoint
from simcrowd.prediction.predictors.registry import SocialPEC
from simcrowd.prediction.predictors.social_pec import (
    SocialPECConfig,
    SocialPECNet,
    ego_frames,
    gaussian_nll_loss,
    scene_pairs,
    to_frame,
)


@dataclass(frozen=True)
class TrainConfig:
    fold: str
    epochs: int = 150
    batch_size: int = 64
    lr: float = 1e-3
    seed: int = 0
    # Wall-clock budget; training stops after the epoch that crosses it (None: no limit).
    max_minutes: float | None = None
    # Mirror each sample across its heading axis with probability 1/2 (walking is left-right
    # symmetric in the egocentric frame). Not in the paper; off reproduces its recipe.
    flip: bool = True
    val_windows: int = 200
    grad_clip: float = 10.0
    # Candidate sampling scales tried on validation after training; (1.0,) keeps the model as trained.
    sample_scales: tuple[float, ...] = (0.75, 1.0, 1.25, 1.5, 2.0)
    model: SocialPECConfig = field(default_factory=SocialPECConfig)

    def __post_init__(self) -> None:
        if self.fold not in (*FOLDS, "all"):
            raise UnknownNameError("fold", self.fold, (*FOLDS, "all"))
        for f in ("epochs", "batch_size", "val_windows"):
            if getattr(self, f) < 1:
                raise ConfigError(f"TrainConfig.{f}: expected >= 1, found {getattr(self, f)}")
        if not self.sample_scales or min(self.sample_scales) <= 0:
            raise ConfigError(
                f"TrainConfig.sample_scales: expected positive values, found {self.sample_scales}"
            )
        if not self.lr > 0:
            raise ConfigError(f"TrainConfig.lr: expected > 0, found {self.lr}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["model"] = self.model.to_dict()
        return d


@dataclass(frozen=True)
class OneStepSet:
    """Egocentric one-step samples: ``target (S, T, 2)``, ``y (S, 2)``; sample s's context is
    ``context[start[s]:start[s+1]]`` of shape (n_s, T, 2)."""

    target: torch.Tensor
    y: torch.Tensor
    context: torch.Tensor
    start: np.ndarray

    @classmethod
    def from_windows(cls, w: Windows, model: SocialPECConfig) -> OneStepSet:
        traj = torch.from_numpy(w.traj)
        obs, nxt = traj[:, : model.obs_len], traj[:, model.obs_len]
        origin, rot = ego_frames(obs, model.still_m)
        owner, neigh = scene_pairs(w.window_index())
        if model.context_radius_m is not None:
            near = np.linalg.norm(
                w.traj[owner, model.obs_len - 1] - w.traj[neigh, model.obs_len - 1], axis=-1
            )
            keep = near <= model.context_radius_m
            owner, neigh = owner[keep], neigh[keep]
        o, n = torch.from_numpy(owner), torch.from_numpy(neigh)
        context = to_frame(obs[n], origin[o], rot[o]) if len(o) else torch.zeros(0, model.obs_len, 2)
        start = np.searchsorted(owner, np.arange(len(traj) + 1))
        y = to_frame(nxt[:, None], origin, rot)[:, 0]
        return cls(to_frame(obs, origin, rot), y, context, start)

    def __len__(self) -> int:
        return len(self.target)

    def batch(self, idx: np.ndarray, flip: np.ndarray | None = None) -> tuple[torch.Tensor, ...]:
        """Targets, next positions, contexts and their owners (positions in the batch) of ``idx``."""
        counts = self.start[idx + 1] - self.start[idx]
        owner = np.repeat(np.arange(len(idx)), counts)
        pair = np.repeat(self.start[idx] - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        target, y, ctx = self.target[idx], self.y[idx], self.context[pair]
        own = torch.from_numpy(owner)
        if flip is not None:
            sign = torch.from_numpy(np.where(flip, -1.0, 1.0).astype(np.float32))
            mirror = torch.stack([torch.ones_like(sign), sign], -1)  # (B, 2): y -> -y where flipped
            target, y, ctx = target * mirror[:, None], y * mirror, ctx * mirror[own][:, None]
        return target, y, ctx, own


def init_patterns(net: SocialPECNet, data: OneStepSet, rng: np.random.Generator) -> None:
    """Start each pattern as a real track segment (targets' for the target encoder, neighbours'
    for the context encoder), so no pattern begins far from every input."""
    for enc, source in ((net.target_enc, data.target), (net.context_enc, data.context)):
        n, length, _ = enc.pec.patterns.shape
        if len(source) == 0:
            continue
        rows = rng.integers(len(source), size=n)
        t0 = rng.integers(source.shape[1] - length + 1, size=n)
        seg = torch.stack([source[r, t : t + length] for r, t in zip(rows, t0, strict=True)])
        with torch.no_grad():
            enc.pec.patterns.copy_(seg)


def train(
    cfg: TrainConfig,
    data_dir: str | os.PathLike[str] | None,
    out: str | os.PathLike[str],
    *,
    progress: bool = True,
) -> dict[str, Any]:
    """Train on ``cfg.fold``'s training split, save the best-on-validation epoch to ``out``.

    The log goes to ``out`` with suffix ``.log.jsonl`` (one JSON object per epoch), written as it
    goes so a killed run keeps both its best checkpoint and its log. Returns the summary.
    """
    out = Path(out)
    log_path = out.with_name(out.name.removesuffix(".safetensors") + ".log.jsonl")
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    seq = cfg.model.obs_len + 1
    train_set = OneStepSet.from_windows(
        load_split(data_dir, cfg.fold, "train", seq_len=seq, min_peds=1), cfg.model
    )
    val_one = OneStepSet.from_windows(
        load_split(data_dir, cfg.fold, "val", seq_len=seq, min_peds=1), cfg.model
    )
    val_all = load_split(data_dir, cfg.fold, "val")
    val_roll = subset_windows(val_all, cfg.val_windows)
    net = SocialPECNet(cfg.model)
    init_patterns(net, train_set, rng)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    n_batches = -(-len(train_set) // cfg.batch_size)
    best: dict[str, Any] = {}
    t_start = time.perf_counter()
    log_path.write_text("")
    bar = tqdm(total=cfg.epochs * n_batches, disable=not progress, unit="batch", dynamic_ncols=True)
    for epoch in range(1, cfg.epochs + 1):
        net.train()
        perm = rng.permutation(len(train_set))
        flips = rng.random(len(train_set)) < 0.5 if cfg.flip else None
        total = 0.0
        for b in range(n_batches):
            idx = perm[b * cfg.batch_size : (b + 1) * cfg.batch_size]
            target, y, ctx, own = train_set.batch(idx, None if flips is None else flips[idx])
            loss = gaussian_nll_loss(net(target, ctx, own), y, cfg.model.min_sigma_m).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            opt.step()
            total += loss.item() * len(idx)
            bar.update()
            if b % 50 == 0:
                bar.set_postfix(epoch=epoch, nll=f"{loss.item():.3f}", **_short(best))
        net.eval()
        with torch.no_grad():
            val_nll = _one_step_nll(net, val_one)
        val = evaluate_windows(SocialPEC(net), val_roll, n_samples=0, rng=np.random.default_rng(0))
        ade, fde = val["ade_ped"], val["fde_ped"]
        row = {
            "epoch": epoch,
            "train_nll": total / len(train_set),
            "val_nll": val_nll,
            "val_ade": ade,
            "val_fde": fde,
            "minutes": (time.perf_counter() - t_start) / 60,
        }
        improved = not best or ade + fde < best["val_ade"] + best["val_fde"]
        if improved:
            best = row
            save_checkpoint(out, net, {"train": cfg.to_dict(), "selected": row})
        with log_path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        bar.set_postfix(epoch=epoch, **_short(best))
        if cfg.max_minutes is not None and row["minutes"] >= cfg.max_minutes:
            break
    bar.close()
    scale, table, cov_report = calibrate_checkpoint(
        out, val_roll, scales=cfg.sample_scales, seed=cfg.seed, progress=progress, cov_windows=val_all
    )
    return {
        "checkpoint": str(out),
        "log": str(log_path),
        "best": best,
        "epochs_run": epoch,
        "sample_scale": scale,
        "calibration": table,
        "cov_calibration": cov_report,
    }


def calibrate_checkpoint(
    path: str | os.PathLike[str],
    windows: Windows,
    *,
    scales: tuple[float, ...] | None,
    seed: int = 0,
    progress: bool = True,
    cov_windows: Windows | None = None,
    n_samples: int = 20,
    method: str = "nll",
    isotropic: bool = False,
    joint_noise: tuple[float, float, float] | None = None,
    laws_only: bool = False,
    laws: bool = True,
) -> tuple[float, list[dict[str, float]], dict[str, Any]]:
    """Calibrate the checkpoint at ``path`` on validation windows and rewrite it; the weights stay as
    they are, bit for bit.

    First the sampling scale (best-of-K ADE + FDE on ``windows`` over ``scales``; None keeps the
    checkpoint's scale and its search table), then the covariance calibration of both forecast forms
    (:func:`fit_cov_calibration` on ``cov_windows``, default ``windows``; the sampled form on
    ``CAL_SAMPLE_WINDOWS`` of them). ``joint_noise`` ``(noise_corr, noise_corr_m, noise_corr_mps)``
    sets the sampling noise's correlation across pedestrians first (None keeps the checkpoint's).
    Returns the scale, the scale search table and the covariance calibration report (also stored in
    the checkpoint's info). ``laws_only`` keeps the sampling scale and the covariance calibration
    and fits only the error laws around it (:func:`fit_error_laws`); ``laws=False`` fits none.
    """
    net, info = read_checkpoint(path)
    where = f"{path}: validation windows"
    if laws_only:
        net.config, law_report = fit_error_laws(
            net,
            cov_windows if cov_windows is not None else windows,
            n_samples=n_samples,
            seed=seed,
            where=where,
        )
        report = dict(info.get("cov_calibration", {}), laws=law_report)
        save_checkpoint(path, net, dict(info, cov_calibration=report))
        return net.config.sample_scale, list(info.get("calibration", [])), report
    if joint_noise is not None:
        rho, length_m, speed_mps = joint_noise
        net.config = dataclasses.replace(
            net.config, noise_corr=rho, noise_corr_m=length_m, noise_corr_mps=speed_mps
        )
    if scales is None:
        scale, table = net.config.sample_scale, list(info.get("calibration", []))
    else:
        scale, table = calibrate_sample_scale(net, windows, scales=scales, seed=seed, progress=progress)
        net.config = dataclasses.replace(net.config, sample_scale=scale)
    config, report = fit_cov_calibration(
        net,
        cov_windows if cov_windows is not None else windows,
        n_samples=n_samples,
        method=method,
        isotropic=isotropic,
        seed=seed,
        where=where,
        laws=laws,
    )
    net.config = config
    save_checkpoint(path, net, dict(info, calibration=table, cov_calibration=report))
    return scale, table, report


def _short(best: dict[str, Any]) -> dict[str, str]:
    if not best:
        return {}
    return {"val_ade": f"{best['val_ade']:.3f}", "val_fde": f"{best['val_fde']:.3f}"}


def _one_step_nll(net: SocialPECNet, data: OneStepSet, batch: int = 1024) -> float:
    total = 0.0
    for b in range(0, len(data), batch):
        idx = np.arange(b, min(b + batch, len(data)))
        target, y, ctx, own = data.batch(idx)
        total += float(gaussian_nll_loss(net(target, ctx, own), y, net.config.min_sigma_m).sum())
    return total / max(len(data), 1)
