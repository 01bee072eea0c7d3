"""The batch: every episode of a study not yet done in ``OUTDIR/results.sqlite``, under a lock on the
folder, each stored as it finishes (by this process only, one transaction per episode), so rerunning
the same study resumes where a killed batch stopped and runs nothing twice.
"""

from __future__ import annotations

import dataclasses
import fcntl
import os
import time
from pathlib import Path
from typing import Any

from simcrowd.batch.executors import Progress, run_inline, run_pool, run_ray
from simcrowd.batch.store import DB_NAME, Store
from simcrowd.batch.study import Episode, Study, check_study, code_version, expand, load_study
from simcrowd.errors import ConfigError, UnknownNameError

BACKENDS = ("local", "ray")
RECORD_MODES = ("none", "failures", "all")  # failures: collisions, timeouts, solver fallbacks
LOCK_NAME = ".lock"


def _lock(outdir: Path) -> int:
    """Hold ``OUTDIR/.lock`` (flock, released by the kernel even on SIGKILL) or refuse."""
    fd = os.open(outdir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise ConfigError(
            f"{outdir}: another batch (pid {holder}) is writing to this folder; wait for it or use another"
        ) from None
    os.ftruncate(fd, 0)
    os.write(fd, str(os.getpid()).encode())
    return fd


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
    if episode_timeout_s is not None and not episode_timeout_s > 0:
        raise ConfigError(
            f"episode_timeout_s: expected a positive number of seconds, found {episode_timeout_s}"
        )
    return check_study(study, outdir, data_dir=data_dir)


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
) -> dict[str, Any]:
    """Run every episode of ``study`` not already done in ``outdir/results.sqlite``.

    ``backend = "ray"`` runs the same episodes as Ray tasks, ``workers`` at a time: on the cluster
    at ``address`` (every node needs simcrowd installed), or on a local Ray instance started for
    the batch when ``address`` is None. Results are stored by this process either way.
    ``recordings``: rerun recordings in ``outdir/recordings/KEY.rrd`` of every episode ("all"), of
    those with a collision, a timeout or a solver fallback ("failures"), or none. ``videos``: the same
    choice for top-down videos, ``outdir/videos/KEY.mp4``.

    ``workers`` > 1 runs them in that many worker processes (one torch thread each); 1 runs
    them in this process, unless ``episode_timeout_s`` (wall seconds) is set, which needs a process
    to kill. An episode that raises, a worker that dies and an episode past its timeout are each
    stored as 'failed' with the reason, and the batch goes on; failed episodes are retried by the
    next run. Returns a summary: counts, wall seconds and paths.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    check_batch(
        study, outdir, workers=workers, data_dir=data_dir, episode_timeout_s=episode_timeout_s,
        backend=backend, recordings=recordings, videos=videos,
    )  # fmt: skip  # before any episode runs, or any file is made
    out = Path(outdir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{out}: cannot make the output folder ({e.strerror})") from None
    episodes = expand(study)
    t0 = time.perf_counter()
    fd = _lock(out)
    store = Store(out / DB_NAME)
    try:
        store.set_meta({"study": study.name, "description": study.description})
        done = store.done_keys()
        todo = [ep for ep in episodes if ep.key not in done]
        if recordings != "none":  # recordings beside the database, named by episode key
            (out / "recordings").mkdir(exist_ok=True)
            rec_dir = (out / "recordings").resolve()
            todo = [
                dataclasses.replace(ep, record_to=str(rec_dir / f"{ep.key[:16]}.rrd"), record_when=recordings)
                for ep in todo
            ]
        if videos != "none":
            (out / "videos").mkdir(exist_ok=True)
            video_dir = (out / "videos").resolve()
            todo = [
                dataclasses.replace(ep, video_to=str(video_dir / f"{ep.key[:16]}.mp4"), video_when=videos)
                for ep in todo
            ]
        bar = Progress(len(episodes), len(episodes) - len(todo), progress)
        bar.stored(store.done_metrics({ep.key for ep in episodes} & done))  # a resumed batch's rates
        counts = {"done": 0, "failed": 0}

        def record(
            ep: Episode, status: str, wall_s: float, result: dict[str, Any] | None, tb: str | None
        ) -> None:
            store.write(ep.key, ep.config(), status, wall_s, result, tb, code_version=code_version())
            counts[status] += 1
            bar.add(status, result)

        try:
            if backend == "ray":
                run_ray(todo, workers, data_dir, episode_timeout_s, address, record)
            elif workers == 1 and episode_timeout_s is None:
                run_inline(todo, data_dir, record)
            else:
                run_pool(todo, workers, data_dir, episode_timeout_s, record)
        finally:
            bar.bar.close()
        return {
            "study": study.name,
            "total": len(episodes),
            "skipped": len(episodes) - len(todo),
            **counts,
            "wall_s": time.perf_counter() - t0,
            "outdir": str(out),
            "database": str(out / DB_NAME),
        }
    finally:
        store.close()
        os.close(fd)  # releases the lock
