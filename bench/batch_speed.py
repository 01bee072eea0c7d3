"""Batch throughput: episodes per second with 1 and 2 workers, and the batch machinery's overhead.

A study of short synthetic episodes (circle-10 cut to ``--seconds`` simulated seconds, go-to-goal
and stop-and-wait with CV forecasts, ``--seeds`` seeds each) run into fresh folders, the same
study each time:

- 1 worker in-process: the overhead is the batch's wall time not spent inside episodes (expansion,
  keys, SQLite writes, progress) as a share of the whole;
- 2 worker processes (forked on Linux, one torch thread each): the speed-up over 1 worker, in episodes per
  second, start-up of the workers included.

    python bench/batch_speed.py --seeds 15
"""

from __future__ import annotations

import argparse
import sqlite3
import tempfile
import time
from pathlib import Path

from simcrowd.tooling.batch import DB_NAME, load_study, run_batch

STUDY = """
scenarios = ["circle-10"]
predictors = ["cv"]
seeds = {{count = {seeds}}}
time_limit_s = {seconds}

[[planners]]
name = "go-to-goal"

[[planners]]
name = "stop-and-wait"
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=15)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        study_path = Path(tmp) / "speed.toml"
        study_path.write_text(STUDY.format(seeds=args.seeds, seconds=args.seconds))
        study = load_study(study_path)
        rates, per = {}, {}
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}"
            t0 = time.perf_counter()
            s = run_batch(study, out, workers=workers, progress=False)
            wall = time.perf_counter() - t0
            with sqlite3.connect(out / DB_NAME) as db:
                inside = sum(w for (w,) in db.execute("SELECT wall_s FROM episodes"))
            rates[workers] = s["done"] / wall
            line = f"{workers} worker{'s' if workers > 1 else ' '}: {s['done']} episodes in {wall:6.2f} s"
            line += f" = {rates[workers]:.2f} episodes/s, {1e3 * inside / s['done']:.0f} ms an episode"
            per[workers] = inside / s["done"]
            if workers == 1:
                line += f"; batch overhead {100 * (wall - inside) / wall:.1f} % of the wall time"
            print(line)
        print(f"speed-up with 2 workers: {rates[2] / rates[1]:.2f}x (target 1.8x)")
        print(f"  (an episode's own time, 1 worker / 2 workers side by side: {per[1] / per[2]:.2f})")


if __name__ == "__main__":
    main()
