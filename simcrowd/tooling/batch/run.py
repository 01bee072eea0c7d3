"""The batch: every episode of a study not yet done in ``OUTDIR/results.sqlite``, under a lock on the
folder, each stored as it finishes (by this process only, one transaction per episode), so rerunning
the same study resumes where a killed batch stopped and runs nothing twice.
"""

from __future__ import annotations

import dataclasses
import fcntl
import importlib.util
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm import tqdm

from simcrowd.core.errors import ConfigError, Interrupted, UnknownNameError
from simcrowd.tooling.batch.executors import Progress, check_ray_address, run_inline, run_pool, run_ray
from simcrowd.tooling.batch.store import DB_NAME, Store, read_finished
from simcrowd.tooling.batch.study import EpisodeSpec, Study, check_study, code_version, expand, load_study

BACKENDS = ("local", "ray")
RECORD_MODES = ("none", "failures", "all")  # failures: collisions, timeouts, solver fallbacks
LOCK_NAME = ".lock"
RAY_CONNECT_TIMEOUT_S = 30.0  # a cluster's head answers in seconds; an unreachable one never does


def _name_part(text: str) -> str:
    """``text`` as part of a file name: a scenario file's stem, anything but letters, digits and
    ``.+-`` as ``-``."""
    if text.endswith(".toml"):
        text = Path(text).stem
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", text).strip("-") or "x"


def video_names(episodes: list[EpisodeSpec]) -> dict[str, str]:
    """Each episode's video and recording name (without ``.mp4`` or ``.rrd``), by key:
    ``SCENARIO_PLANNER_sSEED``, the predictor added where that alone is not unique in the study,
    then the key's first 8 hex digits where that is still not unique (planner options, sweep
    settings). Named over the whole study, so a resumed batch names each episode as the first run
    did."""
    names = {ep.key: f"{_name_part(ep.scenario)}_{_name_part(ep.planner)}_s{ep.seed}" for ep in episodes}
    for extra in (lambda ep: _name_part(ep.predictor), lambda ep: ep.key[:8]):
        counts: dict[str, int] = {}
        for name in names.values():
            counts[name] = counts.get(name, 0) + 1
        names = {
            ep.key: f"{names[ep.key]}_{extra(ep)}" if counts[names[ep.key]] > 1 else names[ep.key]
            for ep in episodes
        }
    return names


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, killed and not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    if not Path("/proc").is_dir():  # macOS: no process table to read; kill() found it
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:  # it ended just now
        return False
    return stat.rpartition(")")[2].split()[:1] != ["Z"]


def _try_lock(path: Path) -> tuple[int | None, int | None]:
    """``(fd, None)`` holding ``path``'s flock, or ``(None, pid written in it)`` when it is held."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    for attempt in range(3):  # a report's brief shared look (lock_holder) is not a batch
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd, None
        except BlockingIOError:
            if attempt < 2:
                time.sleep(0.1)
    text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    os.close(fd)
    return None, int(text) if text.isdigit() else None


def _refused(outdir: Path, holder: int | None) -> ConfigError:
    return ConfigError(
        f"{outdir}: another batch (pid {holder or '?'}) is writing to this folder; wait for it or use another"
    )


def _lock(outdir: Path) -> tuple[int, int | None]:
    """Hold ``OUTDIR/.lock`` (flock, released by the kernel even on SIGKILL) or refuse. Returns the
    descriptor and, when the lock was taken over, the dead holder's pid.

    A lock whose writer is dead but which is still held (by processes it left behind: workers of
    an older simcrowd kept its descriptor) is taken over: a fresh lock file replaces it, under a
    guard lock so that two batches starting at once cannot both take it."""
    path = outdir / LOCK_NAME
    fd, holder = _try_lock(path)
    taken_from = None
    if fd is None:
        if holder is None or _alive(holder):
            raise _refused(outdir, holder)
        guard = os.open(outdir / f"{LOCK_NAME}.guard", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(guard, fcntl.LOCK_EX)  # held for milliseconds by whoever takes over
            fd, holder = _try_lock(path)  # again: another batch may have taken it over meanwhile
            if fd is None:
                if holder is None or _alive(holder):
                    raise _refused(outdir, holder)
                fresh = path.with_name(f"{LOCK_NAME}.{os.getpid()}")
                fd = os.open(fresh, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a new file: nobody else holds it
                os.replace(fresh, path)
                taken_from = holder
                print(
                    f"simcrowd: {path}: its batch (pid {holder}) is gone but left the lock held; taken over",
                    file=sys.stderr,
                )
        finally:
            os.close(guard)
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    return fd, taken_from


def lock_holder(outdir: str | os.PathLike[str]) -> int | None:
    """The pid of the batch writing to ``outdir`` now, or None when none is (no lock, a free one,
    or one whose writer is dead)."""
    path = Path(outdir) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.pread(fd, 32, 0).decode(errors="replace").strip()
            pid = int(text) if text.isdigit() else None
            return pid if pid is None or _alive(pid) else None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def ray_installed() -> bool:
    """Whether the ``ray`` package can be imported (found without importing it: that takes ~1 s)."""
    if "ray" in sys.modules:
        return sys.modules["ray"] is not None
    return importlib.util.find_spec("ray") is not None


def check_batch(
    study: Study,
    outdir: str | os.PathLike[str],
    *,
    workers: int = 1,
    data_dir: str | os.PathLike[str] | None = None,
    episode_timeout_s: float | None = None,
    backend: str = "local",
    recordings: str = "none",
    videos: str = "none",
    ray_connect_timeout_s: float = RAY_CONNECT_TIMEOUT_S,
) -> int:
    """Refuse in one line what :func:`run_batch` would refuse before its first episode: its own
    arguments, then the study whole (:func:`check_study`). Returns the number of episodes."""
    if workers < 1:
        raise ConfigError(f"workers: expected a positive integer, found {workers}")
    if backend not in BACKENDS:
        raise UnknownNameError("backend", backend, BACKENDS)
    if recordings not in RECORD_MODES:
        raise UnknownNameError("recordings mode", recordings, RECORD_MODES)
    if videos not in RECORD_MODES:
        raise UnknownNameError("videos mode", videos, RECORD_MODES)
    if backend == "ray" and not ray_installed():  # before any folder, lock or database is made
        raise ConfigError("--backend ray: the ray package is not installed (pip install 'simcrowd[ray]')")
    if not (isinstance(ray_connect_timeout_s, int | float) and math.isfinite(ray_connect_timeout_s)
            and ray_connect_timeout_s > 0):  # fmt: skip
        raise ConfigError(
            f"ray_connect_timeout_s: expected a positive number of seconds, found {ray_connect_timeout_s!r}"
        )
    if episode_timeout_s is not None and not episode_timeout_s > 0:
        raise ConfigError(
            f"episode_timeout_s: expected a positive number of seconds, found {episode_timeout_s}"
        )
    return check_study(study, outdir, data_dir=data_dir)


# Simulated seconds per wall second and worker assumed before a folder has measured its own: the
# slowest shipped configuration (the MPC on Social-PEC forecasts, circle-10) runs at about real time
# on one core; the baselines run 10-30x faster, so a study of theirs is over-estimated until measured.
ASSUMED_SPEED = 1.0
CONFIRM_OVER_H = 24.0  # the command line asks for --yes above this estimate (--confirm-over)


def estimate_batch(
    study: Study, outdir: str | os.PathLike[str], *, workers: int = 1, episodes: int | None = None
) -> dict[str, Any]:
    """What a batch of ``study`` into ``outdir`` will cost, without expanding it: ``episodes``,
    ``todo`` (not yet done there), ``sim_s`` (the simulated seconds of ``todo`` if every episode ran
    to its time limit: an upper bound), ``speed`` (simulated seconds per wall second and worker,
    measured over the folder's finished episodes, else ASSUMED_SPEED), ``measured`` (how many
    episodes measured it) and ``wall_s`` (the estimate, in wall seconds on ``workers``)."""
    from simcrowd.simulation.scenario import load_scenario

    n = check_study(study, outdir) if episodes is None else episodes  # (check_batch's count)
    limits = dict(study.axes).get("time_limit_s")
    per_scenario = n // max(len(study.scenarios), 1)
    sim_s = 0.0
    for name in study.scenarios:  # each scenario's share of the episodes, at its (mean) time limit
        limit = sum(limits) / len(limits) if limits else load_scenario(name).time_limit_s
        sim_s += per_scenario * float(limit)
    done, sim_done, wall_done = 0, 0.0, 0.0
    db = Path(outdir) / DB_NAME
    if db.is_file():
        _, stored = read_finished(db)
        for ep in stored:
            d, w = ep.metrics.get("duration_s"), ep.wall_s
            if isinstance(d, int | float) and isinstance(w, int | float) and w > 0:
                sim_done, wall_done = sim_done + d, wall_done + w
        done = len(stored)
    speed = sim_done / wall_done if wall_done > 0 else ASSUMED_SPEED
    todo = max(n - done, 0)
    sim_todo = sim_s * todo / n if n else 0.0
    return {
        "episodes": n, "todo": todo, "sim_s": sim_todo, "speed": speed, "measured": done,
        "wall_s": sim_todo / speed / max(workers, 1),
    }  # fmt: skip


def _hours(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.0f} min" if seconds >= 60 else f"{seconds:.0f} s"


def estimate_text(est: dict[str, Any], workers: int) -> str:
    """:func:`estimate_batch` in one line."""
    how = (
        f"measured over {est['measured']} finished episodes here"
        if est["measured"]
        else "assumed: no episode measured here yet"
    )
    left = "" if est["todo"] == est["episodes"] else f", {est['todo']} to run"
    n = est["episodes"]
    return (
        f"{n} episode{'s' * (n != 1)}{left}; at most {_hours(est['sim_s'])} simulated, about "
        f"{_hours(est['wall_s'])} of wall time on {workers} worker{'s' * (workers != 1)} at "
        f"{est['speed']:.2g}x real time each ({how})"
    )


def run_batch(
    study: Study | str | os.PathLike[str],
    outdir: str | os.PathLike[str],
    *,
    workers: int = 1,
    data_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    episode_timeout_s: float | None = None,
    backend: str = "local",
    address: str | None = None,
    recordings: str = "none",
    videos: str = "none",
    ray_connect_timeout_s: float = RAY_CONNECT_TIMEOUT_S,
    announce: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Run every episode of ``study`` not already done in ``outdir/results.sqlite``.

    ``backend = "ray"`` runs the same episodes as Ray tasks, ``workers`` at a time: on the cluster
    at ``address`` (every node needs simcrowd installed), or on a local Ray instance started for
    the batch when ``address`` is None. Results are stored by this process either way.
    ``recordings``: rerun recordings in ``outdir/recordings/SCENARIO_PLANNER_sSEED.rrd``
    (:func:`video_names`) of every episode ("all"), of those with a collision, a timeout or a solver
    fallback ("failures"), or none. ``videos``: the same choice for top-down videos,
    ``outdir/videos/SCENARIO_PLANNER_sSEED.mp4`` under the same names, each contact and how the
    episode ended drawn on it.

    ``workers`` > 1 runs them in that many worker processes (one torch thread each); 1 runs
    them in this process, unless ``episode_timeout_s`` (wall seconds) is set, which needs a process
    to kill. An episode that raises, a worker that dies and an episode past its timeout are each
    stored as 'failed' with the reason, and the batch goes on; failed episodes are retried by the
    next run. Returns a summary: counts, wall seconds and paths.

    SIGTERM (in the main thread) is handled as Ctrl-C is: the workers are stopped and
    :class:`~simcrowd.core.errors.Interrupted` says how many episodes are stored; rerunning resumes.
    ``ray_connect_timeout_s``: how long to wait for the cluster at ``address`` to answer.
    ``announce``: called once everything is checked, before anything is made (the command line
    prints the study's cost there).
    """
    if not isinstance(study, Study):
        study = load_study(study)
    check_batch(
        study, outdir, workers=workers, data_dir=data_dir, episode_timeout_s=episode_timeout_s,
        backend=backend, recordings=recordings, videos=videos, ray_connect_timeout_s=ray_connect_timeout_s,
    )  # fmt: skip  # before any episode runs, or any file is made
    if backend == "ray" and address is not None:  # a cluster that does not answer: nothing made
        check_ray_address(address, ray_connect_timeout_s)
    if announce is not None:
        announce()
    out = Path(outdir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{out}: cannot make the output folder ({e.strerror})") from None
    episodes = expand(study)
    t0 = time.perf_counter()
    fd, taken_from = _lock(out)
    try:
        store = Store(out / DB_NAME)
    except BaseException:
        os.close(fd)
        raise
    restore = _on_sigterm()
    try:
        store.set_meta(
            {"study": study.name, "description": study.description, "episodes": str(len(episodes))}
        )
        done = store.done_keys()
        todo = [ep for ep in episodes if ep.key not in done]
        names = video_names(episodes)  # a recording and a video of one episode share its name
        if recordings != "none":  # recordings beside the database
            (out / "recordings").mkdir(exist_ok=True)
            rec_dir = (out / "recordings").resolve()
            todo = [
                dataclasses.replace(
                    ep, record_to=str(rec_dir / f"{names[ep.key]}.rrd"), record_when=recordings
                )
                for ep in todo
            ]
        if videos != "none":
            (out / "videos").mkdir(exist_ok=True)
            video_dir = (out / "videos").resolve()
            todo = [
                dataclasses.replace(ep, video_to=str(video_dir / f"{names[ep.key]}.mp4"), video_when=videos)
                for ep in todo
            ]
        bar = Progress(len(episodes), len(episodes) - len(todo), progress)
        bar.stored(store.done_metrics({ep.key for ep in episodes} & done))  # a resumed batch's rates
        counts = {"done": 0, "failed": 0}
        unwritten = [0]  # episodes whose recording or video could not be written

        def record(
            ep: EpisodeSpec, status: str, wall_s: float, result: dict[str, Any] | None, tb: str | None
        ) -> None:
            note = (result or {}).get("note")
            if note:  # a recording or video not written (a full disk): the row keeps the metrics
                tqdm.write(f"simcrowd: {ep.key[:16]}: {note}", file=sys.stderr)
                tb = tb or note
                unwritten[0] += 1
            store.write(ep.key, ep.config(), status, wall_s, result, tb, code_version=code_version())
            counts[status] += 1
            bar.add(status, result)

        try:
            if backend == "ray":
                run_ray(todo, workers, data_dir, episode_timeout_s, address, record)
            elif workers == 1 and episode_timeout_s is None:
                run_inline(todo, data_dir, record)
            else:
                run_pool(todo, workers, data_dir, episode_timeout_s, record, inherited=(fd,))
        except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM (_on_sigterm): the workers are stopped
            signum = getattr(e, "signum", signal.SIGINT)
            stored = len(done & {ep.key for ep in episodes}) + counts["done"]
            raise Interrupted(
                signum,
                f"{out}: batch stopped by {signal.Signals(signum).name}, workers stopped; {stored} of "
                f"{len(episodes)} episodes stored; run the same command again to resume",
            ) from None
        finally:
            bar.close()
        return {
            "study": study.name,
            "total": len(episodes),
            "skipped": len(episodes) - len(todo),
            **counts,
            "outputs_not_written": unwritten[0],
            "wall_s": time.perf_counter() - t0,
            "outdir": str(out),
            "database": str(out / DB_NAME),
            **({"lock_taken_over_from_pid": taken_from} if taken_from is not None else {}),
        }
    finally:
        restore()
        store.close()
        os.close(fd)  # releases the lock


def _on_sigterm() -> Any:
    """SIGTERM raises Interrupted (as Ctrl-C raises KeyboardInterrupt) until the returned function
    restores the handler before; only the main thread can have handlers (elsewhere: nothing)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum: int, frame: Any) -> None:
        raise Interrupted(signum)

    before = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, before)
