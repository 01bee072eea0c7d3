"""What clusters do to batches: kill -9, SIGTERM and Ctrl-C to a 2-worker batch, a lock left held by
a dead batch's processes, unreachable or missing Ray, a Ray worker that dies, a store that cannot
be written. Real processes and signals, real SQLite, a real local Ray; nothing is mocked.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from simcrowd.core.errors import ConfigError
from simcrowd.tooling.batch import DB_NAME, LOCK_NAME, run_batch

REPO = Path(__file__).resolve().parents[1]
SIMCROWD = [sys.executable, "-m", "simcrowd.tooling.cli"]

# 24 episodes of about 0.2 s: long enough to be caught midway (the signal comes at the first stored
# one; of 12, an unloaded machine finished them all first), short enough to resume in seconds.
N = 24
STUDY = """
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = {count = 8}
time_limit_s = 8.0

[[planners]]
name = "go-to-goal"
grid = { heading_gain = [1.0, 2.0] }

[[planners]]
name = "stop-and-wait"
"""


def _rows(out: Path) -> dict[str, tuple[str, dict[str, float]]]:
    """Stored rows by key: status and the metrics that do not depend on the wall clock."""
    with contextlib.closing(sqlite3.connect(out / DB_NAME)) as db:
        got = db.execute("SELECT key, status, metrics FROM episodes").fetchall()
    return {
        k: (st, {n: v for n, v in json.loads(m or "{}").items() if not n.startswith("solve_time")})
        for k, st, m in got
    }


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _done(out: Path) -> int:
    try:
        with contextlib.closing(sqlite3.connect(out / DB_NAME)) as db:
            return int(db.execute("SELECT count(*) FROM episodes WHERE status = 'done'").fetchone()[0])
    except sqlite3.OperationalError:  # not made yet
        return 0


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (Linux /proc)."""
    found: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = {int(c) for c in (task / "children").read_text().split()}
            except OSError:
                continue
            todo += list(kids - found)
            found |= kids
    return found


def _alive(pids: set[int]) -> set[int]:
    left = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rpartition(")")[2].split()[0]
        except OSError:
            continue
        if state != "Z":
            left.add(p)
    return left


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, tuple[str, dict]]]:
    d = tmp_path_factory.mktemp("study")
    (d / "study.toml").write_text(STUDY)
    s = run_batch(d / "study.toml", d / "whole", workers=2, progress=False)
    assert (s["done"], s["failed"]) == (N, 0)
    return d / "study.toml", _rows(d / "whole")


needs_proc = pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads /proc (Linux)")


@needs_proc
@pytest.mark.parametrize("how", ["kill -9", "SIGTERM", "SIGINT to the group"])
def test_an_interrupted_two_worker_batch_leaves_nothing_and_resumes_identical(
    how: str, uninterrupted: tuple[Path, dict[str, tuple[str, dict]]], tmp_path: Path
) -> None:
    study, whole = uninterrupted
    out = tmp_path / "out"
    cmd = [*SIMCROWD, "batch", str(study), "--out", str(out), "--workers", "2", "--quiet"]
    # Its own group, as a shell's job; Ctrl-C's default restored, which a test run started in the
    # background of a shell inherits as ignored (and Python then never raises KeyboardInterrupt).
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while _done(out) < 1:
            assert proc.poll() is None and time.monotonic() < deadline, "no episode finished"
            time.sleep(0.05)
        workers = _children(proc.pid)
        assert len(workers) >= 2
        for w in workers:  # a worker holds neither the lock nor the batch's ends of the pipes
            held = {os.readlink(f) for f in Path(f"/proc/{w}/fd").iterdir() if f.is_symlink()}
            assert str(out.resolve() / LOCK_NAME) not in held
        if how == "kill -9":
            os.kill(proc.pid, signal.SIGKILL)
        elif how == "SIGTERM":
            os.kill(proc.pid, signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    deadline = time.monotonic() + 5
    while _alive(workers) and time.monotonic() < deadline:  # they go within half a second
        time.sleep(0.05)
    assert not _alive(workers), f"{how}: workers left behind"
    if how == "kill -9":
        assert proc.returncode == -signal.SIGKILL
    else:
        code = {"SIGTERM": 143, "SIGINT to the group": 130}[how]
        assert proc.returncode == code, err
        lines = err.strip().splitlines()  # the estimate as the batch starts, then the one line
        assert len(lines) == 2 and lines[0].startswith(f"study: {N} episodes; at most"), err
        assert "workers stopped" in lines[1] and f"of {N} episodes stored" in lines[1], err
        assert "Traceback" not in err
    before = _done(out)
    assert 1 <= before < N
    s = run_batch(study, out, workers=2, progress=False)  # no "another batch is writing" refusal
    assert (s["skipped"], s["done"], s["failed"]) == (before, N - before, 0)
    assert _rows(out) == whole


@needs_proc
def test_a_lock_held_by_a_dead_batchs_leftovers_is_taken_over(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A batch that died and left a process holding its lock (what workers that inherited the
    lock's descriptor did): the next batch takes the lock over, saying so in one line."""
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "study.toml").write_text(STUDY.replace("{count = 8}", "[0]"))
    holder = f"""
import fcntl, os, time
fd = os.open({str(out / LOCK_NAME)!r}, os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, str(os.getpid()).encode())
child = os.fork()
if child == 0:  # the leftover keeps the descriptor; its parent, the "batch", ends
    os.close(1)  # (not the pipe the test reads, which would wait for it)
    time.sleep(60)
    os._exit(0)
print(os.getpid(), child, flush=True)
"""
    dead, leftover = map(int, subprocess.check_output([sys.executable, "-c", holder], text=True).split())
    try:
        s = run_batch(tmp_path / "study.toml", out, progress=False)
        assert capsys.readouterr().err.strip() == (
            f"simcrowd: {out / LOCK_NAME}: its batch (pid {dead}) is gone but left the lock held; taken over"
        )
        assert s["lock_taken_over_from_pid"] == dead
        assert _done(out) == 3
    finally:
        try:
            os.kill(leftover, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_live_batch_is_still_refused(tmp_path: Path) -> None:
    """The takeover is only for a dead holder: a lock held by a live process is refused."""
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "study.toml").write_text(STUDY)
    holder = f"""
import fcntl, os, sys, time
fd = os.open({str(out / LOCK_NAME)!r}, os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, str(os.getpid()).encode())
print("held", flush=True)
time.sleep(60)
"""
    proc = subprocess.Popen([sys.executable, "-c", holder], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline() == "held\n"
        with pytest.raises(ConfigError, match=rf"another batch \(pid {proc.pid}\) is writing"):
            run_batch(tmp_path / "study.toml", out, progress=False)
    finally:
        proc.kill()
        proc.wait()


# ---------------------------------------------------------------- Ray


def _batch_cli(
    *args: str, env: dict[str, str] | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*SIMCROWD, "batch", *args], cwd=REPO, capture_output=True, text=True, timeout=timeout,
        env=None if env is None else {**os.environ, **env},
    )  # fmt: skip


@pytest.mark.parametrize("check", [True, False])
def test_a_missing_ray_is_refused_before_anything_is_made(
    tmp_path: Path, check: bool, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from simcrowd.tooling.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # unimportable, as where it was never installed
    (tmp_path / "study.toml").write_text(STUDY)
    out = tmp_path / "out"
    args = [str(tmp_path / "study.toml"), "--out", str(out), "--backend", "ray", *(["--check"] * check)]
    assert main(["batch", *args]) == 2
    r = capsys.readouterr()
    assert "valid" not in r.out
    assert r.err.strip() == (
        "simcrowd: error: --backend ray: the ray package is not installed (pip install 'simcrowd[ray]')"
    )
    assert not out.exists()  # no folder, no lock, no empty database


@pytest.mark.parametrize("check", [False, True])
def test_an_unreachable_ray_address_fails_in_one_line(
    tmp_path: Path, check: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    from simcrowd.tooling.cli import main

    pytest.importorskip("ray")
    (tmp_path / "study.toml").write_text(STUDY)
    t0 = time.monotonic()
    args = ["--out", str(tmp_path / "out"), "--backend", "ray", "--address", "127.0.0.1:1"]
    assert main(["batch", str(tmp_path / "study.toml"), *args, *(["--check"] * check)]) == 2
    assert time.monotonic() - t0 < 30
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("simcrowd: error: ray: no cluster answers at 127.0.0.1:1")
    assert not (tmp_path / "out").exists()


def test_a_ray_address_that_never_answers_times_out(tmp_path: Path) -> None:
    """A port that accepts and says nothing (a firewall's black hole, the wrong service):
    ray.init would wait for ever; the batch gives up at --ray-connect-timeout."""
    pytest.importorskip("ray")
    (tmp_path / "study.toml").write_text(STUDY)
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(8)
        port = srv.getsockname()[1]
        t0 = time.monotonic()
        args = ["--out", str(tmp_path / "out"), "--backend", "ray", "--address", f"127.0.0.1:{port}"]
        r = _batch_cli(str(tmp_path / "study.toml"), *args, "--ray-connect-timeout", "2", timeout=60)
        took = time.monotonic() - t0
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == (
        f"simcrowd: error: ray: the cluster at 127.0.0.1:{port} did not answer within 2 s "
        "(--ray-connect-timeout / ray_connect_timeout_s)"
    )
    assert took < 25


@pytest.mark.xdist_group("ray")
def test_a_ray_worker_that_dies_mid_episode_is_a_failed_row(tmp_path: Path) -> None:
    """A real local Ray: the worker running a long episode is killed; that episode is stored as
    failed with the reason and the batch ends instead of waiting."""
    pytest.importorskip("ray")
    circle = (REPO / "scenarios" / "synthetic" / "circle-5.toml").read_text()
    (tmp_path / "far.toml").write_text(circle.replace("goal = [7.0, 0.0]", "goal = [3000.0, 0.0]"))
    (tmp_path / "study.toml").write_text(
        'scenarios = ["far.toml"]\npredictors = ["cv"]\nseeds = [0]\ntime_limit_s = 3600.0\n\n'
        '[[planners]]\nname = "go-to-goal"\n'
    )
    killed: list[int] = []

    def kill_the_episode() -> None:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not killed:
            for p in Path("/proc").glob("[0-9]*"):
                try:
                    if (p / "cmdline").read_bytes().startswith(b"ray::_ray_episode"):
                        time.sleep(1.0)  # well into the episode
                        os.kill(int(p.name), signal.SIGKILL)
                        killed.append(int(p.name))
                        return
                except (OSError, ValueError):
                    continue
            time.sleep(0.2)

    threading.Thread(target=kill_the_episode, daemon=True).start()
    t0 = time.monotonic()
    s = run_batch(tmp_path / "study.toml", tmp_path / "out", workers=1, progress=False, backend="ray")
    assert killed and time.monotonic() - t0 < 120
    assert (s["done"], s["failed"]) == (0, 1)
    with contextlib.closing(sqlite3.connect(tmp_path / "out" / DB_NAME)) as db:
        (tb,) = db.execute("SELECT traceback FROM episodes").fetchone()
    assert tb.startswith("ray worker failed:"), tb


# ---------------------------------------------------------------- a full disk


def _file_size_limit(limit_bytes: int) -> Callable[[], None]:
    """A child's files cannot grow past ``limit_bytes`` (RLIMIT_FSIZE, EFBIG on write): a full disk
    as a process sees it, without root or a mount. SIGXFSZ ignored, as a disk full raises none."""

    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return apply


def _limited(args: list[str], limit_bytes: int, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([*SIMCROWD, *args], cwd=cwd, capture_output=True, text=True, timeout=180,
                          preexec_fn=_file_size_limit(limit_bytes))  # fmt: skip


def test_a_store_that_cannot_grow_is_one_line_naming_it(tmp_path: Path) -> None:
    (tmp_path / "study.toml").write_text(STUDY)
    out = tmp_path / "out"
    r = _limited(["batch", str(tmp_path / "study.toml"), "--out", str(out), "--quiet"], 40_000)
    assert _done(out) < N  # it stopped there
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    first, line = r.stderr.strip().splitlines()  # the study's cost as it starts, then the one line
    assert first.startswith(f"study: {N} episodes; at most")
    assert line.startswith(f"simcrowd: error: {out / DB_NAME}: cannot write the results store (")
    assert "run the same command again to resume" in line
    stored = _done(out)
    s = run_batch(tmp_path / "study.toml", out, progress=False)  # the store survived: it resumes
    assert (s["skipped"], s["done"]) == (stored, N - stored)


def test_recordings_that_cannot_be_written_keep_their_episodes_rows(tmp_path: Path) -> None:
    """``--record all`` where each recording is larger than a file may grow: every episode's row is
    stored with its metrics, the reason named; no truncated recording is left."""
    # Three episodes of up to 30 s: recordings of 200 KB and more, a store of a few tens of KB.
    study = STUDY.replace("{count = 8}", "[0]").replace("time_limit_s = 8.0", "time_limit_s = 30.0")
    (tmp_path / "study.toml").write_text(study)
    out = tmp_path / "out"
    args = ["batch", str(tmp_path / "study.toml"), "--out", str(out), "--quiet", "--record", "all"]
    r = _limited(args, 150_000)
    assert r.returncode == 1, r.stderr
    assert json.loads(r.stdout)["outputs_not_written"] == 3
    assert "Traceback" not in r.stderr
    rows = _rows(out)
    assert len(rows) == 3 and all(st == "done" and m["duration_s"] > 0 for st, m in rows.values())
    with contextlib.closing(sqlite3.connect(out / DB_NAME)) as db:
        notes = [n for (n,) in db.execute("SELECT traceback FROM episodes")]
    assert all("cannot write the recording (File too large); no partial file was kept" in n for n in notes)
    assert list((out / "recordings").iterdir()) == []


# ---------------------------------------------------------------- report of a study being written


def test_report_says_a_study_is_still_running_and_how_far_it_is(tmp_path: Path) -> None:
    """Two short episodes finish, two that would run for an hour keep the batch writing: the report
    says it is of a study still running, then (the batch stopped) of an incomplete one."""
    from simcrowd.tooling.report import report, study_progress

    circle = (REPO / "scenarios" / "synthetic" / "circle-5.toml").read_text()
    (tmp_path / "far.toml").write_text(circle.replace("goal = [7.0, 0.0]", "goal = [3000.0, 0.0]"))
    study = tmp_path / "study.toml"
    study.write_text(
        'scenarios = ["circle-5", "far.toml"]\npredictors = ["cv"]\nseeds = [0, 1]\ntime_limit_s = 3600.0\n\n'
        '[[planners]]\nname = "go-to-goal"\n'
    )
    out = tmp_path / "out"
    cmd = [*SIMCROWD, "batch", str(study), "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while _done(out) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, "the short episodes did not finish"
            time.sleep(0.1)
        r = report(out)
        assert r["progress"] == (
            f"the study is still running (batch pid {proc.pid}): 2 of 4 episodes finished so far; "
            "this report is of those"
        )
        assert "**Not final**: the study is still running" in r["markdown"]
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 143
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert study_progress(out, 2) == (  # what report() says now (its plots take seconds)
        "the study is incomplete: 2 of 4 episodes finished (failed ones and those not yet run are "
        "missing); rerun its batch to resume"
    )


# ---------------------------------------------------------------- what a study will cost


def test_check_and_batch_say_what_a_study_costs_and_ask_above_the_threshold(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from simcrowd.tooling.cli import main

    (tmp_path / "study.toml").write_text(STUDY.replace("{count = 8}", "[0]"))  # 3 episodes of <= 8 s
    study, out = str(tmp_path / "study.toml"), str(tmp_path / "out")
    assert main(["batch", study, "--out", out, "--check"]) == 0
    assert capsys.readouterr().out.strip() == (
        "study: valid; 3 episodes; at most 24 s simulated, about 24 s of wall time on 1 worker at 1x "
        f"real time each (assumed: no episode measured here yet) (results would go to {out})"
    )
    # 24 s against a threshold of 3.6 s: refused before anything is made.
    assert main(["batch", study, "--out", out, "--quiet", "--confirm-over", "0.001"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("over the 0.001 h of --confirm-over; pass --yes to run it") and "\n" not in err
    assert not Path(out).exists()
    assert main(["batch", study, "--out", out, "--quiet", "--confirm-over", "0.001", "--yes"]) == 0
    assert "3 episodes; at most 24 s simulated" in capsys.readouterr().err
    assert main(["batch", study, "--out", out, "--check"]) == 0  # now measured on this folder
    line = capsys.readouterr().out
    assert (
        "3 episodes, 0 to run; at most 0 s simulated" in line and "measured over 3 finished episodes" in line
    )
