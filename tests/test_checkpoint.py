import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from simcrowd.errors import DataError
from simcrowd.predictors.checkpoint import FORMAT, read_checkpoint, save_checkpoint
from simcrowd.predictors.social_pec import SocialPECConfig, SocialPECNet

SMALL = SocialPECConfig(
    target_patterns=4, target_channels=5, context_patterns=6, context_channels=7, hidden=(9,)
)


def test_round_trip_keeps_weights_config_and_info(tmp_path: Path) -> None:
    net = SocialPECNet(SMALL)
    save_checkpoint(tmp_path / "w.safetensors", net, {"seed": 3})
    back, info = read_checkpoint(tmp_path / "w.safetensors")
    assert back.config == SMALL and info == {"seed": 3}
    for k, v in net.state_dict().items():
        assert torch.equal(back.state_dict()[k], v)
    assert not back.training


def test_corrupt_and_truncated_files_are_refused(tmp_path: Path) -> None:
    good = tmp_path / "good.safetensors"
    save_checkpoint(good, SocialPECNet(SMALL))
    data = good.read_bytes()
    trunc = tmp_path / "trunc.safetensors"
    trunc.write_bytes(data[: len(data) // 2])
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00\x01not a checkpoint" * 10)
    for p in (trunc, junk):
        with pytest.raises(DataError, match=f"{p}: not a readable safetensors checkpoint"):
            read_checkpoint(p)
    with pytest.raises(DataError, match="checkpoint not found"):
        read_checkpoint(tmp_path / "missing.safetensors")


def test_mismatched_tensors_name_the_key(tmp_path: Path) -> None:
    net = SocialPECNet(SMALL)
    tensors = dict(net.state_dict())
    meta = {"format": FORMAT, "config": json.dumps(SMALL.to_dict()), "info": "{}"}
    bad_shape = dict(tensors, **{"head.0.weight": torch.zeros(3, 3)})
    save_file(bad_shape, str(tmp_path / "shape.safetensors"), metadata=meta)
    with pytest.raises(DataError, match=r"'head.0.weight' has shape \(3, 3\)"):
        read_checkpoint(tmp_path / "shape.safetensors")
    missing = {k: v for k, v in tensors.items() if k != "head.0.bias"}
    save_file(missing, str(tmp_path / "missing.safetensors"), metadata=meta)
    with pytest.raises(DataError, match=r"missing \['head.0.bias'\]"):
        read_checkpoint(tmp_path / "missing.safetensors")
    save_file(tensors, str(tmp_path / "nometa.safetensors"))
    with pytest.raises(DataError, match="expected format"):
        read_checkpoint(tmp_path / "nometa.safetensors")
    bad_cfg = dict(meta, config=json.dumps({"target_patterns": 4, "colour": "red"}))
    save_file(tensors, str(tmp_path / "cfg.safetensors"), metadata=bad_cfg)
    with pytest.raises(DataError, match=r"unknown model key\(s\) \['colour'\]"):
        read_checkpoint(tmp_path / "cfg.safetensors")
    nan = dict(tensors, **{"head.0.bias": torch.full_like(tensors["head.0.bias"], float("nan"))})
    save_file(nan, str(tmp_path / "nan.safetensors"), metadata=meta)
    with pytest.raises(DataError, match="NaN"):
        read_checkpoint(tmp_path / "nan.safetensors")
