"""Social-PEC weights as safetensors: tensors plus the model configuration in the header.

Loading never runs pickled code; a corrupt, truncated or mismatched file raises ``DataError``
naming the file and what does not match.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from simcrowd.core.errors import ConfigError, DataError
from simcrowd.prediction.predictors.social_pec import SocialPECConfig, SocialPECNet

FORMAT = "simcrowd.social_pec/1"


def save_checkpoint(
    path: str | os.PathLike[str], net: SocialPECNet, info: dict[str, Any] | None = None
) -> None:
    """Write ``net`` and its configuration (and ``info``, e.g. how it was trained) to ``path``."""
    meta = {
        "format": FORMAT,
        "config": json.dumps(net.config.to_dict()),
        "info": json.dumps(info or {}),
    }
    tensors = {k: v.detach().contiguous() for k, v in net.state_dict().items()}
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    os.replace(tmp, path)  # a killed save never leaves a half-written checkpoint


def read_checkpoint(path: str | os.PathLike[str]) -> tuple[SocialPECNet, dict[str, Any]]:
    """The network stored in ``path`` (in eval mode) and its ``info`` dict."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: checkpoint not found")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError) as e:
        raise DataError(f"{path}: not a readable safetensors checkpoint ({e})") from None
    if meta.get("format") != FORMAT:
        raise DataError(f"{path}: expected format {FORMAT!r} in the header, found {meta.get('format')!r}")
    try:
        config = SocialPECConfig.from_dict(json.loads(meta["config"]), where=f"{path}: config")
        info = json.loads(meta.get("info", "{}"))
    except (KeyError, json.JSONDecodeError, TypeError, ConfigError) as e:
        raise DataError(f"{path}: bad model configuration in the header ({e})") from None
    net = SocialPECNet(config)
    expected = net.state_dict()
    missing = sorted(set(expected) - set(tensors))
    extra = sorted(set(tensors) - set(expected))
    if missing or extra:
        raise DataError(
            f"{path}: tensors do not match the configuration (missing {missing}, unexpected {extra})"
        )
    for k, v in expected.items():
        if tensors[k].shape != v.shape:
            raise DataError(
                f"{path}: tensor {k!r} has shape {tuple(tensors[k].shape)}, "
                f"the configuration expects {tuple(v.shape)}"
            )
        if not torch.isfinite(tensors[k]).all():
            raise DataError(f"{path}: tensor {k!r} holds NaN or infinite values")
    net.load_state_dict(tensors)
    return net.eval(), info
