"""Faults a cluster deals a batch, against a 2-worker ``simcrowd batch``: kill -9, SIGTERM, SIGINT to
the process group, a full disk and an unreachable Ray address. Each fault is dealt to a real batch
process midway; then the same command runs again and its rows are compared with those of one
uninterrupted run (every metric but the wall-clock solve times). Per fault it prints "resumed,
identical", or what went wrong (processes left behind, a traceback, rows that differ).

The full disk is a small tmpfs mounted for the run (root only; ``mount -o remount,size=`` makes
room before the rerun); where mounting is refused it says so and falls back to a file-size limit
(RLIMIT_FSIZE) on the batch process, lifted for the rerun.

    python bench/fault_battery.py --page docs/results/fault-battery.md
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SIMCROWD = [sys.executable, "-m", "simcrowd.tooling.cli"]

STUDY = """
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = {{count = {seeds}}}
time_limit_s = {seconds}

[[planners]]
name = "go-to-goal"
grid = {{ heading_gain = [1.0, 2.0] }}

[[planners]]
name = "stop-and-wait"
"""


def rows(out: Path) -> dict[str, tuple[str, dict[str, object]]]:
    with contextlib.closing(sqlite3.connect(out / "results.sqlite")) as db:
        got = db.execute("SELECT key, status, metrics FROM episodes").fetchall()
    return {
        k: (st, {n: v for n, v in json.loads(m or "{}").items() if not n.startswith("solve_time")})
        for k, st, m in got
    }


def done(out: Path) -> int:
    try:
        with contextlib.closing(sqlite3.connect(out / "results.sqlite")) as db:
            return int(db.execute("SELECT count(*) FROM episodes WHERE status = 'done'").fetchone()[0])
    except sqlite3.Error:
        return 0


def descendants(pid: int) -> set[int]:
    found: set[int] = set()
    todo = [pid]
    while todo:
        for task in Path(f"/proc/{todo.pop()}/task").glob("*"):
            try:
                kids = {int(c) for c in (task / "children").read_text().split()} - found
            except OSError:
                continue
            found |= kids
            todo += list(kids)
    return found


def alive(pids: set[int]) -> set[int]:
    left = set()
    for p in pids:
        try:
            if Path(f"/proc/{p}/stat").read_text().rpartition(")")[2].split()[0] != "Z":
                left.add(p)
        except OSError:
            pass
    return left


def batch(study: Path, out: Path, *extra: str, **kw: object) -> subprocess.Popen[str]:
    cmd = [*SIMCROWD, "batch", str(study), "--out", str(out), "--workers", "2", "--quiet", *extra]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, **kw)  # type: ignore[call-overload]  # fmt: skip


def wait_rows(out: Path, proc: subprocess.Popen[str], n: int = 3, timeout_s: float = 120) -> bool:
    deadline = time.monotonic() + timeout_s
    while done(out) < n:
        if proc.poll() is not None or time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def verdict(out: Path, whole: dict[str, tuple[str, dict[str, object]]], notes: list[str]) -> str:
    got = rows(out)
    if got != whole:
        differ = sum(got.get(k) != v for k, v in whole.items())
        notes.append(f"{differ} of {len(whole)} rows differ from the uninterrupted run")
    return "resumed, identical" if not notes else "; ".join(notes)


def signal_fault(
    how: str, study: Path, root: Path, whole: dict[str, tuple[str, dict[str, object]]]
) -> tuple[str, str]:
    out = root / how.replace(" ", "-")
    proc = batch(study, out)
    notes: list[str] = []
    if not wait_rows(out, proc):
        return how, "the batch ended before it could be interrupted"
    workers = descendants(proc.pid)
    t0 = time.monotonic()
    if how == "kill -9":
        os.kill(proc.pid, signal.SIGKILL)
    elif how == "SIGTERM":
        os.kill(proc.pid, signal.SIGTERM)
    else:
        os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    while alive(workers) and time.monotonic() - t0 < 5:
        time.sleep(0.05)
    stopped_s = time.monotonic() - t0
    if alive(workers):
        notes.append(f"{len(alive(workers))} worker processes left behind")
        for p in alive(workers):
            os.kill(p, signal.SIGKILL)
    if "Traceback" in err:
        notes.append("a traceback was printed")
    before = done(out)
    rerun = batch(study, out)
    _, err2 = rerun.communicate(timeout=600)
    if rerun.returncode != 0:
        notes.append(f"the rerun exited {rerun.returncode}: {err2.strip().splitlines()[-1:]}")
    # The last line it printed (kill -9 leaves it none of its own: the estimate it began with).
    last = err.strip().splitlines()[-1] if err.strip() and how != "kill -9" else "(killed: nothing)"
    detail = f"exit {proc.returncode}, {before} rows kept, workers gone in {stopped_s:.1f} s; said: {last}"
    return how, f"{verdict(out, whole, notes)} ({detail})"


def full_disk(study: Path, root: Path, whole: dict[str, tuple[str, dict[str, object]]]) -> tuple[str, str]:
    mnt = root / "small-disk"
    mnt.mkdir()
    out = mnt / "out"
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(mnt)],
                             capture_output=True, text=True)  # fmt: skip
    notes: list[str] = []
    how = "a 160 KB tmpfs"
    preexec: Callable[[], None] | None = None
    if mounted.returncode != 0:
        how = f"RLIMIT_FSIZE 96 KB (mount refused: {mounted.stderr.strip() or mounted.returncode})"

        def preexec() -> None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (96_000, 96_000))

    try:
        proc = batch(study, out, preexec_fn=preexec)
        _, err = proc.communicate(timeout=600)
        lines = err.strip().splitlines()
        said = lines[-1] if lines else "(nothing printed)"
        if proc.returncode == 0:
            notes.append("the disk never filled (the batch finished)")
        if "Traceback" in err:
            notes.append("a traceback was printed")
        before = done(out)
        if mounted.returncode == 0:  # make room: what an operator does
            subprocess.run(["mount", "-o", "remount,size=64m", str(mnt)], check=True)
        rerun = batch(study, out)
        _, err2 = rerun.communicate(timeout=600)
        if rerun.returncode != 0:
            notes.append(f"the rerun exited {rerun.returncode}: {err2.strip().splitlines()[-1:]}")
        result = verdict(out, whole, notes)
    finally:
        if mounted.returncode == 0:
            subprocess.run(["umount", str(mnt)], check=False)
    return f"full disk ({how})", f"{result} (exit {proc.returncode}, {before} rows kept; said: {said})"


def unreachable_ray(
    study: Path, root: Path, whole: dict[str, tuple[str, dict[str, object]]]
) -> tuple[str, str]:
    out = root / "ray"
    t0 = time.monotonic()
    proc = batch(study, out, "--backend", "ray", "--address", "127.0.0.1:1", "--ray-connect-timeout", "20")
    _, err = proc.communicate(timeout=120)
    took = time.monotonic() - t0
    lines = err.strip().splitlines()
    notes = []
    if proc.returncode != 2 or len(lines) != 1:
        notes.append(f"exit {proc.returncode} with {len(lines)} lines")
    if out.exists():
        notes.append("an output folder was made")
    rerun = batch(study, out)  # the same study on the local backend, as a user would fall back
    _, err2 = rerun.communicate(timeout=600)
    if rerun.returncode != 0:
        notes.append(f"the rerun exited {rerun.returncode}: {err2.strip().splitlines()[-1:]}")
    said = lines[-1] if lines else "(nothing printed)"
    return "unreachable Ray (127.0.0.1:1)", f"{verdict(out, whole, notes)} (refused in {took:.1f} s: {said})"


SIGNALS = ("kill -9", "SIGTERM", "SIGINT to the group")
OTHER_FAULTS = {"full disk": full_disk, "unreachable Ray": unreachable_ray}
FAULTS = (*SIGNALS, *OTHER_FAULTS)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=8, help="seeds of the study (3 configurations each)")
    ap.add_argument("--seconds", type=float, default=8.0, help="simulated seconds an episode")
    ap.add_argument("--page", help="write the results as a docs page (e.g. docs/results/fault-battery.md)")
    ap.add_argument(
        "--fault", action="append", choices=FAULTS, help="deal only these (repeatable; default all)"
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fault-battery-") as tmp:
        root = Path(tmp)
        study = root / "study.toml"
        study.write_text(STUDY.format(seeds=args.seeds, seconds=args.seconds))
        n = 3 * args.seeds
        t0 = time.monotonic()
        ref = batch(study, root / "whole")
        ref.communicate(timeout=900)
        whole = rows(root / "whole")
        print(f"uninterrupted: {len(whole)} of {n} episodes in {time.monotonic() - t0:.1f} s", flush=True)
        results = []
        for name in args.fault or FAULTS:
            if name in SIGNALS:
                results.append(signal_fault(name, study, root, whole))
            else:
                results.append(OTHER_FAULTS[name](study, root, whole))
            print(f"{results[-1][0]}: {results[-1][1]}", flush=True)
        # The folders are temporary: named from the battery's root, not by where it happened to be.
        results = [(how, res.replace(str(root), "ROOT")) for how, res in results]
    if args.page:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from docs_page import write

        body = (
            f"Faults dealt to a real `simcrowd batch --workers 2` of {n} short episodes (circle-5, "
            f"{args.seconds:g} s, go-to-goal at two gains and stop-and-wait, CV forecasts) midway, after its "
            "third stored "
            'episode; then the same command again. "resumed, identical": the rerun completed the '
            "study and every row equals the uninterrupted run's (all metrics but the wall-clock "
            "solve times), no worker process was left behind and no traceback printed. ROOT is the "
            "battery's temporary folder.\n\n"
            "| fault | result |\n|---|---|\n"
            + "".join(f"| {how} | {res.replace('|', '/')} |\n" for how, res in results)
        )
        data = {"episodes": n, "faults": [{"fault": how, "result": res} for how, res in results]}
        print(f"wrote {write(args.page, 'Fault battery', body, data)}")
    return 0 if all(r.startswith("resumed, identical") for _, r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
