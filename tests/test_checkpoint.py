import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from simcrowd.core.errors import DataError
from simcrowd.core.types import History
from simcrowd.prediction.predictors.checkpoint import FORMAT, read_checkpoint, save_checkpoint
from simcrowd.prediction.predictors.registry import SocialPEC
from simcrowd.prediction.predictors.social_pec import SocialPECConfig, SocialPECNet, rollout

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


CALIBRATED = dataclasses.replace(
    SMALL, cov_scale=((1.5, 2.0),) * 12, sampled_cov_scale=tuple((1.0 + h / 10, 1.2) for h in range(12))
)


def test_calibration_round_trips_in_the_header(tmp_path: Path) -> None:
    net = SocialPECNet(CALIBRATED)
    save_checkpoint(tmp_path / "w.safetensors", net)
    back, _ = read_checkpoint(tmp_path / "w.safetensors")
    assert back.config == CALIBRATED
    with safe_open(str(tmp_path / "w.safetensors"), framework="pt") as f:
        header = json.loads(f.metadata()["config"])
    assert header["cov_scale"][0] == [1.5, 2.0] and len(header["sampled_cov_scale"]) == 12


def test_a_checkpoint_from_before_the_calibration_loads_with_identity_calibration(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = SocialPECNet(SMALL)
    old = {k: v for k, v in SMALL.to_dict().items() if k not in ("cov_scale", "sampled_cov_scale")}
    meta = {"format": FORMAT, "config": json.dumps(old), "info": "{}"}
    save_file(dict(net.state_dict()), str(tmp_path / "old.safetensors"), metadata=meta)
    back, _ = read_checkpoint(tmp_path / "old.safetensors")
    assert back.config.cov_scale == () and back.config.sampled_cov_scale == ()
    # Identity: the running-sum covariance exactly, as an uncalibrated checkpoint gives.
    hist = torch.cumsum(torch.full((3, 8, 2), 0.4), 1) + torch.arange(3.0)[:, None, None]
    fc = SocialPEC(back).forecast(
        History.full(hist.numpy()), horizon=5, n_samples=0, rng=np.random.default_rng(0)
    )
    _, step_cov = rollout(back, hist, horizon=5, n_samples=0)
    want = step_cov[0].cumsum(1).double().numpy()
    np.testing.assert_array_equal(fc.cov, 0.5 * (want + want.swapaxes(-1, -2)))
    # The same weights with a calibration: the same mean, the scaled covariance.
    cal = SocialPEC(SocialPECNet(CALIBRATED))
    cal.net.load_state_dict(back.state_dict())
    fc2 = cal.forecast(History.full(hist.numpy()), horizon=5, n_samples=0, rng=np.random.default_rng(0))
    assert np.array_equal(fc2.mean, fc.mean) and not np.allclose(fc2.cov, fc.cov)


def test_bad_calibration_in_the_header_is_refused(tmp_path: Path) -> None:
    net = SocialPECNet(SMALL)
    bad = dict(SMALL.to_dict(), cov_scale=[[1.0, -1.0]])
    meta = {"format": FORMAT, "config": json.dumps(bad), "info": "{}"}
    save_file(dict(net.state_dict()), str(tmp_path / "bad.safetensors"), metadata=meta)
    with pytest.raises(DataError, match=r"bad model configuration.*cov_scale"):
        read_checkpoint(tmp_path / "bad.safetensors")
