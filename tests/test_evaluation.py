import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from simcrowd.cli import main
from simcrowd.data import load_split, subset_windows
from simcrowd.errors import UnknownNameError
from simcrowd.evaluation import calibrate_sample_scale, evaluate_windows, window_batches
from simcrowd.predictors.checkpoint import save_checkpoint
from simcrowd.predictors.registry import WEIGHT_NAMES, SocialPEC, shipped_weights
from simcrowd.predictors.social_pec import MODEL_CONFIGS, SocialPECConfig, SocialPECNet, model_config
from simcrowd.types import History

SMALL = SocialPECConfig(
    target_patterns=6, target_channels=6, context_patterns=6, context_channels=6, hidden=(8,)
)


def test_batches_cover_every_window_once(tiny_data: Path) -> None:
    w = load_split(tiny_data, "univ", "test")
    batches = window_batches(w, 20)
    assert batches[0][0] == 0 and batches[-1][1] == w.n_windows
    assert all(a < b for a, b in batches) and all(b == c for (_, b), (c, _) in itertools.pairwise(batches))


def test_evaluation_is_reproducible_and_seed_dependent(tiny_data: Path, tmp_path: Path, capsys) -> None:
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "w.safetensors", SocialPECNet(SMALL))
    args = ["predict", "evaluate", "--data", str(tiny_data), "--weights", str(tmp_path / "w.safetensors")]

    def run(*extra: str) -> dict:
        assert main([*args, "--json", "--quiet", "--fold", "eth", "--fold", "zara1", *extra]) == 0
        return json.loads(capsys.readouterr().out)["results"]["social-pec"]

    first, again, other = run(), run(), run("--seed", "1")
    for f in ("eth", "zara1"):
        for k in ("ade_ped", "fde_ped", "ade_scene", "fde_scene", "nll"):
            assert first[f][k] == again[f][k]
    assert first["eth"]["ade_ped"] != other["eth"]["ade_ped"]
    assert "average" not in first  # only over all five folds


def test_more_samples_never_hurt_best_of_k(tiny_data: Path) -> None:
    net = SocialPECNet(SMALL).eval()
    w = load_split(tiny_data, "hotel", "test")
    r5 = evaluate_windows(SocialPEC(net), w, n_samples=5, rng=np.random.default_rng(0))
    r40 = evaluate_windows(SocialPEC(net), w, n_samples=40, rng=np.random.default_rng(0))
    assert r40["ade_ped"] <= r5["ade_ped"] and r40["fde_ped"] <= r5["fde_ped"]


def test_calibration_picks_the_best_candidate(tiny_data: Path) -> None:
    net = SocialPECNet(SMALL).eval()
    w = subset_windows(load_split(tiny_data, "eth", "val"), 10)
    scale, table = calibrate_sample_scale(net, w, scales=[0.5, 1.0, 3.0])
    assert [r["sample_scale"] for r in table] == [0.5, 1.0, 3.0]
    assert scale == min(table, key=lambda r: r["ade_ped"] + r["fde_ped"])["sample_scale"]
    assert net.config.sample_scale == 1.0  # the network is left as it was


def test_named_model_configs() -> None:
    assert model_config("paper") == SocialPECConfig()
    assert set(MODEL_CONFIGS) >= {"paper", "residual-r4"}
    with pytest.raises(UnknownNameError, match="did you mean 'paper'"):
        model_config("papr")


@pytest.mark.parametrize("name", WEIGHT_NAMES)
def test_shipped_weights_load_and_forecast(name: str) -> None:
    pec = SocialPEC.load(fold=name)
    assert pec.info["train"]["fold"] == name
    assert shipped_weights(name).name == f"social_pec_{name}.safetensors"
    hist = History.full(
        np.stack([np.c_[np.arange(8.0) * 0.5, np.zeros(8)], np.c_[np.zeros(8), 4 - np.arange(8.0) * 0.5]])
    )
    fc = pec.forecast(hist, horizon=12, n_samples=0, rng=np.random.default_rng(0))
    assert fc.mean.shape == (2, 12, 2) and np.isfinite(fc.cov).all()
    # A walker alone on a straight line keeps walking forward at about its speed.
    assert 4.5 < fc.mean[0, -1, 0] < 10.5 and abs(fc.mean[0, -1, 1]) < 1.5


def test_shipped_model_beats_constant_velocity_on_the_eth_test_fold(real_data: Path, capsys) -> None:
    assert (
        main(
            [
                "predict",
                "evaluate",
                "--data",
                str(real_data),
                "--fold",
                "eth",
                "--predictor",
                "social-pec",
                "--predictor",
                "cv",
                "--json",
                "--quiet",
            ]
        )
        == 0
    )
    res = json.loads(capsys.readouterr().out)["results"]
    pec, cv = res["social-pec"]["eth"], res["cv"]["eth"]
    assert pec["n_peds"] == 181
    assert pec["ade_ped"] < cv["ade_ped"] and pec["fde_ped"] < cv["fde_ped"]
    assert pec["ade_scene"] < cv["ade_scene"] and pec["fde_scene"] < cv["fde_scene"]


def test_weights_folder_gives_each_fold_its_own(tmp_path: Path) -> None:
    from simcrowd.evaluation import fold_weights

    assert fold_weights(None, "eth") is None
    assert fold_weights(tmp_path, "zara1") == tmp_path / "social_pec_zara1.safetensors"
    assert fold_weights(tmp_path / "one.safetensors", "eth") == tmp_path / "one.safetensors"
