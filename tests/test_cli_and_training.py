import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from simcrowd.prediction.predictors.checkpoint import read_checkpoint
from simcrowd.prediction.predictors.social_pec import SocialPECConfig
from simcrowd.prediction.training import TrainConfig, train
from simcrowd.tooling.cli import main

SMALL = SocialPECConfig(
    target_patterns=8, target_channels=8, context_patterns=8, context_channels=8, hidden=(16,)
)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "simcrowd.tooling.cli", *args], capture_output=True, text=True
    )


@pytest.mark.parametrize(
    "cmd", [[], ["predict"], ["predict", "train"], ["predict", "evaluate"], ["benchmark"], ["data", "check"]]
)
def test_every_command_has_help(cmd: list[str]) -> None:
    r = run_cli(*cmd, "--help")
    assert r.returncode == 0 and "usage: simcrowd" in r.stdout


def test_run_help_names_every_planner_and_predictor() -> None:
    from simcrowd.prediction.predictors.registry import PREDICTORS, predictor_plugin
    from simcrowd.simulation.planners import PLANNERS, planner_plugin
    from simcrowd.tooling.cli import build_parser

    commands = next(a for a in build_parser()._actions if a.dest == "command").choices
    assert isinstance(commands, dict)
    run = commands["run"]
    helps = {a.dest: a.help or "" for a in run._actions}

    def named(text: str) -> set[str]:  # "go-to-goal (default), stand-still, ...; or a plugin" -> the names
        return {n.strip().split(" ")[0] for n in text.split(";")[0].split(",")}

    # An installed plugin (tests/test_plugins.py) is not one of the names the help lists.
    assert named(helps["planner"]) == {n for n in PLANNERS if planner_plugin(n).builtin}
    assert named(helps["predictor"]) == {n for n in PREDICTORS if predictor_plugin(n).builtin} | {"oracle"}
    assert "package.module:attr" in helps["planner"] and "package.module:attr" in helps["predictor"]


def test_bad_input_is_one_line_and_exit_2(tiny_data: Path, tmp_path: Path) -> None:
    r = run_cli("predict", "evaluate", "--data", str(tiny_data), "--predictor", "cv-headng", "--quiet")
    assert r.returncode == 2
    assert r.stderr.strip() == (
        "simcrowd: error: unknown predictor 'cv-headng'; did you mean 'cv-heading'? "
        "(valid: cv, cv-heading, cv-speed, social-pec, social-pec-conformal, social-pec-t)"
    )
    r = run_cli("predict", "evaluate", "--data", str(tmp_path / "none"), "--quiet")
    assert (
        r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "data folder not found" in r.stderr
    )
    r = run_cli("predict", "train", "--fold", "ethh", "--data", str(tiny_data))
    assert r.returncode == 2 and "did you mean 'eth'" in r.stderr


def test_evaluate_json_has_every_fold_and_the_average(
    tiny_data: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(["predict", "evaluate", "--data", str(tiny_data), "--predictor", "cv", "--json", "--quiet"]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    per = out["results"]["cv"]
    assert set(per) == {"eth", "hotel", "univ", "zara1", "zara2", "average"}
    for key in ("ade_ped", "fde_ped", "ade_scene", "fde_scene", "nll"):
        assert np.isfinite(per["average"][key])
    # Constant velocity is deterministic: both conventions agree for it.
    assert per["eth"]["ade_ped"] == pytest.approx(per["eth"]["ade_scene"])


def test_training_learns_is_seeded_and_keeps_its_log(tiny_data: Path, tmp_path: Path) -> None:
    torch.set_num_threads(1)
    cfg = TrainConfig(fold="eth", epochs=4, seed=5, model=SMALL, val_windows=20)
    a = train(cfg, tiny_data, tmp_path / "a.safetensors", progress=False)
    train(cfg, tiny_data, tmp_path / "b.safetensors", progress=False)
    log = [json.loads(line) for line in Path(a["log"]).read_text().splitlines()]
    assert [r["epoch"] for r in log] == [1, 2, 3, 4]
    assert log[-1]["train_nll"] < log[0]["train_nll"]  # it learns
    log_b = [json.loads(line) for line in (tmp_path / "b.log.jsonl").read_text().splitlines()]
    losses = ("train_nll", "val_nll", "val_ade", "val_fde")
    assert [[r[k] for k in losses] for r in log] == [[r[k] for k in losses] for r in log_b]  # bit for bit
    net_a, info = read_checkpoint(tmp_path / "a.safetensors")
    net_b, _ = read_checkpoint(tmp_path / "b.safetensors")
    for k, v in net_a.state_dict().items():
        assert torch.equal(v, net_b.state_dict()[k]), k  # same seed, same weights
    assert info["train"]["seed"] == 5 and info["selected"]["epoch"] == a["best"]["epoch"]
    best = min(log, key=lambda r: r["val_ade"] + r["val_fde"])
    assert a["best"]["epoch"] == best["epoch"]  # selected on validation
