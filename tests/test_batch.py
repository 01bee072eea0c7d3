"""Batch runs: study files, stable keys, the SQLite store, resume after SIGKILL, failures, the lock.

Real SQLite, real processes; tiny studies (circle-5 cut to a few simulated seconds, ~50 ms an episode).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import shared_toml

import simcrowd.tooling.batch.executors
import simcrowd.tooling.batch.study
from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.scenario import Scenario, load_scenario
from simcrowd.tooling.batch import (
    DB_NAME,
    EpisodeSpec,
    code_digest,
    code_version,
    expand,
    load_study,
    run_batch,
    run_one,
)

REPO = Path(__file__).resolve().parents[1]

TINY = """
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = {count = 2}
time_limit_s = 3.0

[[planners]]
name = "go-to-goal"
grid = { heading_gain = [1.0, 2.0] }

[[planners]]
name = "stop-and-wait"
"""


# Passes every check a study gets before it runs, then fails as its episodes start (the spawn cannot
# place its pedestrian clear of the robot): a failure only running can find.
CROWDED = shared_toml("crowded.toml")


def write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def rows(outdir: Path) -> list[tuple[str, str, str | None]]:
    with sqlite3.connect(outdir / DB_NAME) as db:
        return db.execute("SELECT key, status, traceback FROM episodes ORDER BY key").fetchall()


def test_expand_and_stable_keys(tmp_path: Path) -> None:
    study = load_study(write(tmp_path, TINY))
    eps = expand(study)
    assert len(eps) == (2 + 1) * 2  # (go-to-goal x 2 gains + stop-and-wait) x 2 seeds
    assert eps[0].options == (("heading_gain", 1.0),)
    keys = [e.key for e in eps]
    assert len(set(keys)) == len(keys)
    assert keys == [e.key for e in expand(load_study(write(tmp_path, TINY, "again.toml")))]
    changed = expand(load_study(write(tmp_path, TINY.replace("2.0]", "2.5]"), "changed.toml")))
    assert keys[:2] == [e.key for e in changed[:2]] and keys[2:4] != [e.key for e in changed[2:4]]


def test_shipped_risk_sweep_loads() -> None:
    study = load_study(REPO / "scenarios" / "studies" / "risk-sweep.toml")
    assert study.predictors == ("cv", "social-pec", "oracle") and study.seeds == (0,)
    n_scenes = len(study.scenarios)
    assert n_scenes > 0 and len(expand(study)) == n_scenes * (4 + 1 + 1) * 3


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (('name = "go-to-goal"', 'name = "go-to-gaol"'), "did you mean 'go-to-goal'?"),
        (("[1.0, 2.0]", "[]"), "key 'planners[0].grid.heading_gain': expected a non-empty list"),
        (("heading_gain =", "heading_gian ="), "did you mean 'heading_gain'?"),
        (('["cv"]', '["cvv"]'), "key 'predictors': unknown predictor 'cvv'"),
        (('["circle-5"]', '["circle-55"]'), "unknown scenario 'circle-55'"),
        (("{count = 2}", "[0, -1]"), "key 'seeds'"),
        (("time_limit_s", "time_limt_s"), "did you mean 'time_limit_s'?"),
    ],
)
def test_validation_names_file_and_key(tmp_path: Path, edit: tuple[str, str], message: str) -> None:
    path = write(tmp_path, TINY.replace(*edit))
    with pytest.raises(ConfigError, match=r"study\.toml") as err:
        load_study(path)
    assert message in str(err.value)


def test_batch_writes_one_row_per_episode_and_resumes(tmp_path: Path) -> None:
    study, out = write(tmp_path, TINY), tmp_path / "out"
    s1 = run_batch(study, out, progress=False)
    assert (s1["total"], s1["done"], s1["failed"], s1["skipped"]) == (6, 6, 0, 0)
    got = rows(out)
    assert sorted(k for k, _, _ in got) == sorted(e.key for e in expand(load_study(study)))
    with sqlite3.connect(out / DB_NAME) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        metrics, config = db.execute("SELECT metrics, config FROM episodes LIMIT 1").fetchone()
    m = json.loads(metrics)
    assert m["timeout"] == 1.0 and m["time_to_goal_s"] is None  # NaN stored as null
    assert json.loads(config)["time_limit_s"] == 3.0
    s2 = run_batch(study, out, progress=False, workers=2)  # resume: nothing left to run
    assert (s2["skipped"], s2["done"], s2["failed"]) == (6, 0, 0)
    assert rows(out) == got


def test_the_code_digest_sees_an_uncommitted_edit(tmp_path: Path) -> None:
    """Editing a planner's source changes the digest (committed or not); caches do not."""
    tree = tmp_path / "pkg"
    shutil.copytree(REPO / "simcrowd" / "simulation" / "planners", tree / "planners")
    before = code_digest(tree)
    (tree / "planners" / "__pycache__").mkdir(exist_ok=True)
    (tree / "planners" / "__pycache__" / "baselines.cpython-311.pyc").write_bytes(b"stale")
    assert code_digest(tree) == before
    with (tree / "planners" / "baselines.py").open("a") as f:
        f.write("\n# a researcher's edit\n")
    assert code_digest(tree) != before
    assert code_version().endswith(code_digest(REPO / "simcrowd")[:16])


def test_a_study_reruns_its_episodes_after_a_code_change(tmp_path: Path, monkeypatch) -> None:
    """Resuming over the same code skips every episode; over edited code (another digest) none."""
    study, out = write(tmp_path, TINY), tmp_path / "out"
    assert run_batch(study, out, progress=False)["done"] == 6
    assert run_batch(study, out, progress=False)["skipped"] == 6
    edited = code_version().split("+")[0] + "+" + "0" * 16
    monkeypatch.setattr(simcrowd.tooling.batch.study, "code_version", lambda: edited)
    again = run_batch(study, out, progress=False)
    assert (again["done"], again["skipped"]) == (6, 0)
    assert len(rows(out)) == 12  # the old code's rows stay, beside the new ones


def _failing_study(tmp_path: Path) -> Path:
    """TINY over circle-5 and a scenario whose episodes fail as they start (6 done, 6 failed)."""
    write(tmp_path, CROWDED, "crowded.toml")
    return write(tmp_path, TINY.replace('["circle-5"]', '["circle-5", "crowded.toml"]'))


def test_failures_are_stored_and_the_batch_goes_on(tmp_path: Path) -> None:
    s = run_batch(_failing_study(tmp_path), tmp_path / "out", progress=False)
    assert (s["done"], s["failed"]) == (6, 6)
    failed = [tb for _, status, tb in rows(tmp_path / "out") if status == "failed" and tb is not None]
    assert len(failed) == 6 and all("ScenarioError" in tb and "could not place" in tb for tb in failed)


def _hanging_study(tmp_path: Path) -> Path:
    """go-to-goal toward a goal 3 km away with a 1 h limit (~1 min of wall time), and go-to-goal in
    a scenario that passes validation but fails as its episode starts."""
    circle = (REPO / "scenarios" / "synthetic" / "circle-5.toml").read_text()
    write(tmp_path, circle.replace("goal = [7.0, 0.0]", "goal = [3000.0, 0.0]"), "far.toml")
    write(tmp_path, CROWDED, "crowded.toml")
    text = TINY.replace('["circle-5"]', '["far.toml", "crowded.toml"]').replace("{count = 2}", "[0]")
    text = text.replace("time_limit_s = 3.0", "time_limit_s = 3600.0").replace("[1.0, 2.0]", "[2.0]")
    return write(tmp_path, text.replace('\n[[planners]]\nname = "stop-and-wait"\n', ""))


def test_pool_timeout_marks_failed_and_goes_on(tmp_path: Path) -> None:
    t0 = time.perf_counter()
    s = run_batch(
        _hanging_study(tmp_path), tmp_path / "out", workers=2, progress=False, episode_timeout_s=3.0
    )
    assert time.perf_counter() - t0 < 20
    assert (s["total"], s["done"], s["failed"]) == (2, 0, 2)
    tbs = sorted(tb for _, _, tb in rows(tmp_path / "out") if tb is not None)
    assert any("timed out" in tb for tb in tbs) and any("could not place" in tb for tb in tbs)


def test_dead_worker_marks_failed_and_goes_on(tmp_path: Path) -> None:
    def kill_workers() -> None:  # once both workers have started and one is stuck in the long episode
        time.sleep(5.0)
        for child in multiprocessing.active_children():
            os.kill(child.pid or 0, signal.SIGKILL)

    threading.Thread(target=kill_workers, daemon=True).start()
    t0 = time.perf_counter()
    s = run_batch(_hanging_study(tmp_path), tmp_path / "out", workers=2, progress=False)
    assert time.perf_counter() - t0 < 20
    assert (s["total"], s["done"], s["failed"]) == (2, 0, 2)
    tbs = sorted(tb for _, _, tb in rows(tmp_path / "out") if tb is not None)
    assert any("worker process died (exit code -9)" in tb for tb in tbs)


def _start_batch(study: Path, out: Path) -> subprocess.Popen[bytes]:
    code = "from simcrowd.tooling.batch import run_batch; " + (
        f"run_batch({str(study)!r}, {str(out)!r}, progress=False)"
    )
    return subprocess.Popen([sys.executable, "-c", code], cwd=REPO)


def _wait_for_done_row(out: Path, proc: subprocess.Popen[bytes], timeout_s: float = 30.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the batch finished before it could be interrupted"
        if (out / DB_NAME).exists():
            try:
                with sqlite3.connect(out / DB_NAME) as db:
                    n = db.execute("SELECT count(*) FROM episodes WHERE status = 'done'").fetchone()[0]
                if n:
                    return int(n)
            except sqlite3.OperationalError:  # table not made yet
                pass
        time.sleep(0.05)
    raise AssertionError("no episode finished in time")


# 30 episodes: enough that a batch is still running when its first row lands, few enough to rerun.
LONGER = TINY.replace("{count = 2}", "{count = 10}").replace("time_limit_s = 3.0", "time_limit_s = 8.0")
N_LONGER = 30


def test_sigkill_midway_then_rerun_completes_each_once(tmp_path: Path) -> None:
    study, out = write(tmp_path, LONGER), tmp_path / "out"
    proc = _start_batch(study, out)
    try:
        _wait_for_done_row(out, proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    before = {k for k, status, _ in rows(out) if status == "done"}
    assert 0 < len(before) < N_LONGER
    s = run_batch(study, out, progress=False, workers=2)
    assert s["skipped"] == len(before) and s["done"] == N_LONGER - len(before) and s["failed"] == 0
    got = rows(out)
    assert len(got) == N_LONGER == len({k for k, _, _ in got}) and all(st == "done" for _, st, _ in got)
    assert sorted(k for k, _, _ in got) == sorted(e.key for e in expand(load_study(study)))


def test_second_batch_on_the_same_folder_is_refused(tmp_path: Path) -> None:
    study, out = write(tmp_path, LONGER), tmp_path / "out"
    proc = _start_batch(study, out)
    try:
        _wait_for_done_row(out, proc)
        with pytest.raises(ConfigError, match=r"another batch \(pid \d+\) is writing to this folder"):
            run_batch(study, out, progress=False)
    finally:
        proc.kill()
        proc.wait(10)


@pytest.mark.xdist_group("ray")
def test_the_ray_backend_runs_the_same_episodes_on_a_real_local_ray(tmp_path: Path) -> None:
    """A real Ray instance (started for the batch): the same rows as the local backend, failures
    stored with the episode's own traceback, and a rerun on Ray resumes."""
    pytest.importorskip("ray")
    study = _failing_study(tmp_path)  # six episodes fail
    local = run_batch(study, tmp_path / "local", progress=False)
    s = run_batch(study, tmp_path / "ray", workers=2, progress=False, backend="ray")
    assert (s["done"], s["failed"]) == (local["done"], local["failed"]) == (6, 6)
    assert [(k, st) for k, st, _ in rows(tmp_path / "ray")] == [
        (k, st) for k, st, _ in rows(tmp_path / "local")
    ]
    failed = [tb for _, st, tb in rows(tmp_path / "ray") if st == "failed" and tb is not None]
    assert len(failed) == 6 and all("ScenarioError" in tb and "could not place" in tb for tb in failed)
    assert stored_metrics(tmp_path / "ray") == stored_metrics(tmp_path / "local")  # wherever it runs
    again = run_batch(study, tmp_path / "ray", workers=2, progress=False, backend="ray")
    assert (again["skipped"], again["done"]) == (6, 0)  # failed ones are retried (and fail again)


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.mark.xdist_group("ray")
def test_a_study_on_a_two_node_ray_cluster_gives_the_local_rows(tmp_path: Path) -> None:
    """The way to run on a real cluster (docs/studies.md): `ray start --head`, a second node with
    `ray start --address`, then `simcrowd batch --backend ray --address`. Two single-CPU nodes on
    loopback: the two episodes running at once are on different nodes."""
    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).with_name("ray")
    port, temp = _free_port(), tempfile.mkdtemp(prefix="simcrowd-ray-")  # short: Ray's socket paths
    address = f"127.0.0.1:{port}"
    common = ["--node-ip-address", "127.0.0.1", "--num-cpus", "1", "--disable-usage-stats"]
    head = [str(ray_cli), "start", "--head", "--port", str(port), "--include-dashboard", "false"]
    try:
        subprocess.run([*head, "--temp-dir", temp, *common], check=True, capture_output=True, timeout=120)
        subprocess.run(
            [str(ray_cli), "start", "--address", address, *common],
            check=True,
            capture_output=True,
            timeout=120,
        )
        probe = "import ray, sys; ray.init(address=sys.argv[1]); print(sum(n['Alive'] for n in ray.nodes()))"
        nodes = subprocess.run(
            [sys.executable, "-c", probe, address], capture_output=True, text=True, timeout=120
        )
        assert nodes.stdout.split()[-1] == "2", nodes.stderr[-2000:]
        study = write(tmp_path, TINY)
        local = run_batch(study, tmp_path / "local", progress=False, workers=2)
        cli = [
            sys.executable,
            "-m",
            "simcrowd.tooling.cli",
            "batch",
            str(study),
            "--out",
            str(tmp_path / "ray"),
        ]
        r = subprocess.run(
            [*cli, "--backend", "ray", "--address", address], capture_output=True, text=True, timeout=600
        )
        assert r.returncode == 0, r.stderr[-2000:]
    finally:
        subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)
    assert local["done"] == 6 and rows(tmp_path / "ray") == rows(tmp_path / "local")
    assert stored_metrics(tmp_path / "ray") == stored_metrics(tmp_path / "local")  # to the last digit


def stored_metrics(outdir: Path) -> list[tuple[str, dict[str, Any]]]:
    """Each stored episode's metrics but its solve times (wall-clock, so never equal)."""
    with sqlite3.connect(outdir / DB_NAME) as db:
        got = db.execute("SELECT key, metrics FROM episodes WHERE status = 'done' ORDER BY key").fetchall()
    return [(k, {n: v for n, v in json.loads(m).items() if not n.startswith("solve_time")}) for k, m in got]


def test_an_unknown_backend_is_refused(tmp_path: Path) -> None:
    with pytest.raises(UnknownNameError, match="did you mean 'ray'"):
        run_batch(write(tmp_path, TINY), tmp_path / "out", backend="rya", progress=False)


def test_recordings_of_failures_only(tmp_path: Path) -> None:
    """``recordings = "failures"`` keeps the rerun files of episodes with a collision, a timeout
    or a solver fallback and drops the others; every kept file is a real recording, named as the
    episode's failure video is (scenario, planner, seed; the key's digits where options differ)."""
    from simcrowd.tooling.batch.run import video_names

    study = write(tmp_path, TINY)
    s = run_batch(study, tmp_path / "out", progress=False, recordings="failures", videos="failures")
    with sqlite3.connect(tmp_path / "out" / DB_NAME) as db:
        got = {k: json.loads(m) for k, m in db.execute("SELECT key, metrics FROM episodes")}
    failing = {k for k, m in got.items() if m["collision"] or m["timeout"] or m["fallback_count"]}
    names = video_names(expand(load_study(study)))
    files = {p.stem for p in (tmp_path / "out" / "recordings").glob("*.rrd")}
    assert s["done"] == 6 and failing and files == {names[k] for k in failing}
    assert files == {p.stem for p in (tmp_path / "out" / "videos").glob("*.mp4")}
    # Stop-and-wait's two seeds are told apart by the seed alone, and no name is a bare hash.
    assert {"circle-5_stop-and-wait_s0", "circle-5_stop-and-wait_s1"} <= files
    assert all(n.startswith("circle-5_") for n in files)
    assert all(p.read_bytes()[:4] == b"RRF2" for p in (tmp_path / "out" / "recordings").glob("*.rrd"))


# ---------------------------------------------------------------- robot-awareness sweeps

AWARE = shared_toml("aware-study.toml")


REPLAY = shared_toml("replay-biwi-eth.toml")


def test_awareness_multiplies_the_grid(tmp_path: Path) -> None:
    study = load_study(write(tmp_path, AWARE))
    assert study.robot_awareness == (0.0, 1.0)
    eps = expand(study)
    assert [(e.setting("robot_awareness"), e.seed) for e in eps] == [(0.0, 0), (1.0, 0)]
    assert [e.config()["robot_awareness"] for e in eps] == [0.0, 1.0]
    assert len({e.key for e in eps}) == 2
    three = load_study(
        write(tmp_path, AWARE.replace("[0]", "[0, 1, 2]").replace("1.0]", "0.5, 1]"), "3.toml")
    )
    assert three.robot_awareness == (0.0, 0.5, 1.0)  # integers read as numbers
    assert len(expand(three)) == 3 * 3
    with_mpc = AWARE + '\n[[planners]]\nname = "mpc"\ngrid = { delta = [0.05, 0.2] }\n'
    assert len(expand(load_study(write(tmp_path, with_mpc, "mpc.toml")))) == 2 * (1 + 2)


def test_keys_without_awareness_are_unchanged(tmp_path: Path) -> None:
    """A study without the key keeps the keys it always had (the config and its hash of a study that
    sweeps nothing), so existing stores resume; a swept value changes the key."""
    (ep,) = expand(load_study(write(tmp_path, AWARE.replace("robot_awareness = [0.0, 1.0]\n", ""))))
    assert ep.setting("robot_awareness") is None and "robot_awareness" not in ep.config()
    old = EpisodeSpec("circle-5", "go-to-goal", (), "cv", 0, (("time_limit_s", 2.0),))
    assert ep.key == old.key
    digest = hashlib.sha256((REPO / "scenarios" / "synthetic" / "circle-5.toml").read_bytes()).hexdigest()
    material = {
        "scenario": "circle-5", "planner": "go-to-goal", "options": {}, "predictor": "cv", "seed": 0,
        "time_limit_s": 2.0, "scenario_sha256": digest, "code": code_version(),
    }  # fmt: skip
    assert (
        ep.key
        == hashlib.sha256(json.dumps(material, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    )
    assert dataclasses.replace(old, settings=(*old.settings, ("robot_awareness", 0.5))).key != old.key


IN_RANGE = "scenario 'circle-5' refuses {}: expected a number in [0, 1], found {}"
NUMBER = "scenario 'circle-5' refuses {}: expected a finite number, found {}"


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("[0.0, 1.5]", IN_RANGE.format(1.5, 1.5)),
        ("[-0.1]", IN_RANGE.format(-0.1, -0.1)),
        ('[0.5, "a"]', NUMBER.format("'a'", "'a'")),
        ("[true]", NUMBER.format(True, True)),
        ('"a"', "expected a non-empty list of values, found 'a'"),
        ("0.5", "expected a non-empty list of values, found 0.5"),
        ("[]", "expected a non-empty list of values, found []"),
        ("[0.5, 0.5]", "expected a list without repeated values, found [0.5, 0.5]"),
        ("[0, 0.0]", "expected a list without repeated values, found [0, 0.0]"),
    ],
)
def test_bad_awareness_values_are_refused(tmp_path: Path, value: str, expected: str) -> None:
    """By the scenario's own checks (the same words a scenario file gets), in one line naming the
    study file, the key and the scenario that refuses the value."""
    path = write(tmp_path, AWARE.replace("[0.0, 1.0]", value))
    with pytest.raises(ConfigError) as err:
        load_study(path)
    assert str(err.value) == f"{path}: key 'robot_awareness': {expected}"


def test_awareness_over_a_replay_scenario_is_refused(tmp_path: Path) -> None:
    """Named: the first replay scenario (files beside the study, so shipped names may change)."""
    write(tmp_path, REPLAY, "replay-a.toml")
    write(tmp_path, REPLAY, "replay-b.toml")
    path = write(tmp_path, AWARE.replace('["circle-5"]', '["circle-5", "replay-a.toml", "replay-b.toml"]'))
    fine = AWARE.replace('["circle-5"]', '["circle-5", "replay-a.toml"]').replace(
        "robot_awareness = [0.0, 1.0]\n", ""
    )
    assert load_study(write(tmp_path, fine, "without.toml")).robot_awareness is None  # fine without the key
    with pytest.raises(ConfigError) as err:
        load_study(path)
    assert str(err.value) == (
        f"{path}: key 'robot_awareness': scenario '{tmp_path / 'replay-a.toml'}' refuses 0.0: replayed "
        "pedestrians follow their recording (only for source = 'social-pec' or 'hand-over')"
    )


def test_awareness_counts_toward_the_episode_limit(tmp_path: Path) -> None:
    text = AWARE.replace("[0]", "{count = 300000}").replace("[0.0, 1.0]", "[0.0, 0.25, 0.5, 1.0]")
    with pytest.raises(ConfigError, match="expands to 1200000 episodes, more than 1000000"):
        load_study(write(tmp_path, text))


def test_run_one_applies_the_awareness(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    seen = []
    real = simcrowd.tooling.batch.executors.run_episode

    def spy(scenario: Scenario, *args: Any, **kwargs: Any) -> Any:
        seen.append(scenario.crowd.robot_awareness)
        return real(scenario, *args, **kwargs)

    monkeypatch.setattr(simcrowd.tooling.batch.executors, "run_episode", spy)
    short = ("time_limit_s", 0.5)
    run_one(EpisodeSpec("circle-5", "go-to-goal", (), "cv", 0, (short, ("robot_awareness", 0.0))))
    run_one(EpisodeSpec("circle-5", "go-to-goal", (), "cv", 0, (short,)))
    assert seen == [0.0, 0.5]  # the study's value, then the scenario's own
    replay = str(write(tmp_path, REPLAY, "replay.toml"))
    refused = r"replay\.toml: key 'pedestrians.robot_awareness': replayed pedestrians"
    with pytest.raises(ConfigError, match=refused):
        run_one(EpisodeSpec(replay, "go-to-goal", (), "cv", 0, (short, ("robot_awareness", 0.0))))


def test_the_batch_stores_the_awareness(tmp_path: Path) -> None:
    out = tmp_path / "out"
    s = run_batch(write(tmp_path, AWARE), out, progress=False)
    assert (s["total"], s["done"], s["failed"]) == (2, 2, 0)
    with sqlite3.connect(out / DB_NAME) as db:
        configs = [json.loads(c) for (c,) in db.execute("SELECT config FROM episodes")]
        meta = dict(db.execute("SELECT key, value FROM meta"))
    db.close()
    assert sorted(c["robot_awareness"] for c in configs) == [0.0, 1.0]
    assert meta["study"] == "study"
    again = run_batch(write(tmp_path, AWARE), out, progress=False)
    assert (again["skipped"], again["done"]) == (2, 0)


def test_grids_of_one_planner_that_share_a_point_are_refused(tmp_path: Path) -> None:
    """Each episode once: two tables of a planner may split its grid, not repeat a point of it."""
    two = TINY.replace('name = "stop-and-wait"', 'name = "go-to-goal"\ngrid = { heading_gain = [3.0, 2.0] }')
    path = write(tmp_path, two)
    with pytest.raises(ConfigError) as err:
        load_study(path)
    assert str(err.value) == (
        f"{path}: key 'planners[1]': repeats the 'go-to-goal' episodes of 'planners[0]' at "
        "heading_gain = 2.0; give each grid point once"
    )
    split = load_study(write(tmp_path, two.replace("[3.0, 2.0]", "[3.0]"), "split.toml"))
    eps = expand(split)
    assert len(eps) == 3 * 2 and len({e.key for e in eps}) == len(eps)


# ---------------------------------------------------------------- the forecast clock

TICKS = """
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = [0]
time_limit_s = 3.0
forecast_clock = "ticks"

[[planners]]
name = "stop-and-wait"
"""


def test_the_forecast_clock_is_read_and_keyed(tmp_path: Path) -> None:
    """ "ticks" reaches every episode and its key; a study without the key is on the control clock
    with the keys it always had (``test_keys_without_awareness_are_unchanged`` pins that hash)."""
    (ep,) = expand(load_study(write(tmp_path, TICKS)))
    assert ep.setting("forecast_clock") == "ticks" and ep.config()["forecast_clock"] == "ticks"
    (plain,) = expand(load_study(write(tmp_path, TICKS.replace('forecast_clock = "ticks"\n', ""), "c.toml")))
    assert plain.setting("forecast_clock") == "control" and "forecast_clock" not in plain.config()
    assert ep.key != plain.key
    assert dataclasses.replace(ep, settings=(("time_limit_s", 3.0),)).key == plain.key
    explicit = dataclasses.replace(ep, settings=(("time_limit_s", 3.0), ("forecast_clock", "control")))
    assert explicit.key == plain.key  # the control clock said out loud is the same episode


@pytest.mark.parametrize(("value", "expected"), [('"tick"', "did you mean 'ticks'?"), ("1", "a string")])
def test_a_bad_forecast_clock_is_refused(tmp_path: Path, value: str, expected: str) -> None:
    path = write(tmp_path, TICKS.replace('"ticks"', value))
    with pytest.raises(ConfigError) as err:
        load_study(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: key 'forecast_clock': ") and expected in msg and "\n" not in msg


def test_run_one_forecasts_on_the_study_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """On the ticks clock the predictor is asked about once per 0.4 s tick instead of every 0.1 s
    control step; the stored metrics are those of run_episode on that clock."""
    calls: list[int] = []
    real = simcrowd.tooling.batch.executors.run_episode

    def spy(*args: Any, **kwargs: Any) -> Any:
        r = real(*args, **kwargs)
        calls.append(r.predictor_calls)
        return r

    monkeypatch.setattr(simcrowd.tooling.batch.executors, "run_episode", spy)
    limit = ("time_limit_s", 3.0)
    control = run_one(EpisodeSpec("circle-5", "stop-and-wait", (), "cv", 0, (limit,)))
    ticks = run_one(
        EpisodeSpec("circle-5", "stop-and-wait", (), "cv", 0, (limit, ("forecast_clock", "ticks")))
    )
    assert calls[0] == 30 and 8 <= calls[1] <= 12  # 3 s: 30 control steps, 8 ticks (+ newcomers)
    monkeypatch.undo()
    sc = dataclasses.replace(load_scenario("circle-5"), time_limit_s=3.0)
    direct = run_episode(sc, episode_planner("stop-and-wait", sc), episode_predictor("cv", sc), seed=0,
                         forecast_clock="ticks")  # fmt: skip

    def steady(m: dict[str, float]) -> str:  # all but the wall-clock solve times
        return json.dumps({k: v for k, v in m.items() if not k.startswith("solve_time")})

    assert steady(ticks["metrics"]) == steady(direct.metrics)
    assert set(control["metrics"]) == set(ticks["metrics"])


def test_the_batch_stores_the_forecast_clock(tmp_path: Path) -> None:
    out = tmp_path / "out"
    s = run_batch(write(tmp_path, TICKS), out, progress=False)
    assert (s["total"], s["done"], s["failed"]) == (1, 1, 0)
    with sqlite3.connect(out / DB_NAME) as db:
        (config,) = [json.loads(c) for (c,) in db.execute("SELECT config FROM episodes")]
    db.close()
    assert config["forecast_clock"] == "ticks"


def test_shipped_awareness_sweep_loads() -> None:
    study = load_study(REPO / "scenarios" / "studies" / "awareness-sweep.toml")
    assert study.robot_awareness == (0.0, 0.25, 0.5, 1.0) and study.predictors == ("cv",)
    assert len(expand(study)) == 4 * 4 * 4 * 3 and study.description
