"""Training time of one fold: times a short run of the shipped recipe and projects the full one.

Prints seconds per epoch (training plus the per-epoch validation), the calibration time, and the
projected wall time of the shipped 100-epoch run on the chosen threads; beside it, the wall time
the shipped weights' own logs recorded.

    python bench/training_speed.py --data ../shared/data/eth_ucy [--fold eth] [--epochs 3] [--threads 2]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from simcrowd.prediction.predictors.registry import WEIGHT_NAMES, shipped_weights
from simcrowd.prediction.predictors.social_pec import model_config
from simcrowd.prediction.training import TrainConfig, train

SHIPPED_EPOCHS = 100


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--fold", default="eth")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = TrainConfig(fold=args.fold, epochs=args.epochs, model=model_config("residual-r4"))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = train(cfg, args.data, Path(tmp) / "w.safetensors", progress=False)
        total = time.perf_counter() - t0
        log = [json.loads(line) for line in Path(summary["log"]).read_text().splitlines()]
    epoch_s = log[-1]["minutes"] * 60 / len(log)
    calib_s = total - log[-1]["minutes"] * 60
    print(
        f"fold {args.fold}, {args.threads} threads, residual-r4: "
        f"{epoch_s:.1f} s per epoch (incl. validation), calibration {calib_s:.0f} s"
    )
    print(f"  projected {SHIPPED_EPOCHS}-epoch run: {(SHIPPED_EPOCHS * epoch_s + calib_s) / 60:.1f} min")
    for name in WEIGHT_NAMES:
        try:
            log_path = shipped_weights(name).with_name(f"social_pec_{name}.log.jsonl")
            last = json.loads(log_path.read_text().splitlines()[-1])
        except (OSError, IndexError, ValueError):  # a missing log is reported, not fatal
            print(f"  shipped {name}: no log")
            continue
        print(
            f"  shipped {name}: {last['epoch']} epochs in {last['minutes']:.1f} min "
            "(its log; 1 thread, two runs sharing 2 cores)"
        )


if __name__ == "__main__":
    main()
