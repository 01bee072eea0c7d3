"""Running episodes: one episode (:func:`run_one`), and the ways a batch runs many — in this process
(``run_inline``), in worker processes of its own (``run_pool``: a hung worker is killed, a dead one
replaced) or as Ray tasks (``run_ray``) — each handing every finished or failed episode to a
``record`` callback in the parent process; and the progress bar.

Every process that runs episodes keeps the robot-free counterfactual crowds it computed
(:data:`COUNTERFACTUALS`): the planners of a study share each (scenario, seed)'s. So every runner
takes the episodes grouped by what their counterfactual depends on (:func:`by_crowd`), and the
pool hands a worker the rest of its group before a new one.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from tqdm import tqdm

from simcrowd.core.errors import ConfigError, SimCrowdError, StorageError
from simcrowd.core.kernels import kernel_pins
from simcrowd.simulation.counterfactual import CounterfactualCache
from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.feasibility import add_avoidability
from simcrowd.simulation.record import video_frames
from simcrowd.tooling.batch.axes import axis_named, load_with
from simcrowd.tooling.batch.study import EpisodeSpec, adopt_import_path, adopt_plugins, runtime_plugins
from simcrowd.viz.video import frames_path, write_video

# This process's counterfactual crowds (a forked worker starts with a copy of its parent's); None
# computes each episode's afresh (bench/counterfactual_reuse.py's "before").
COUNTERFACTUALS: CounterfactualCache | None = CounterfactualCache()


def crowd_group(episode: EpisodeSpec) -> tuple[str, str, int]:
    """What an episode's counterfactual crowd depends on among its settings: the scenario, the
    axes written into it and the seed (not the planner, predictor or run options). Only an order:
    the cache's own key (:func:`~simcrowd.simulation.counterfactual.counterfactual_key`) decides
    what is shared."""
    written = [(name, value) for name, value in episode.settings if axis_named(name).scenario]
    return episode.scenario, repr(written), episode.seed


def by_crowd(todo: list[EpisodeSpec]) -> list[list[EpisodeSpec]]:
    """``todo`` in groups of one :func:`crowd_group` each, in the order each group first appears
    (and the episodes within it in theirs)."""
    groups: dict[tuple[str, str, int], list[EpisodeSpec]] = {}
    for ep in todo:
        groups.setdefault(crowd_group(ep), []).append(ep)
    return list(groups.values())


def run_one(episode: EpisodeSpec, data_dir: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Run one episode: its metrics (the avoidability keys measured too, for a crowd that does not
    react: :func:`~simcrowd.simulation.feasibility.measure_avoidability`), timings (s) and end reason. Each of
    the episode's settings is written into the scenario (a scenario key, judged by the scenario's own
    loader) or passed to ``run_episode`` (a run option)."""
    axes = [(axis_named(name), value) for name, value in episode.settings]
    scenario = load_with(episode.scenario, {a.key: v for a, v in axes if a.scenario})
    run_options = {a.name: v for a, v in axes if not a.scenario}
    planner = episode_planner(episode.planner, scenario, **dict(episode.options))
    predictor = episode_predictor(episode.predictor, scenario)
    rec = episode.record_to if episode.record_when != "none" else None
    r = run_episode(
        scenario, planner, predictor, seed=episode.seed, data_dir=data_dir, record=rec,
        counterfactual_cache=COUNTERFACTUALS, **run_options,
    )  # fmt: skip
    add_avoidability(r, scenario)
    m = r.metrics
    failure = m["collision"] > 0 or m["timeout"] > 0 or m["fallback_count"] > 0
    if rec is not None and episode.record_when == "failures" and not failure:
        Path(rec).unlink(missing_ok=True)  # a run that raised keeps its recording (run_episode wrote it)
        frames_path(rec).unlink(missing_ok=True)
    notes = [r.recording_error] if r.recording_error else []
    wanted = episode.video_when == "all" or (episode.video_when == "failures" and failure)
    if episode.video_to is not None and wanted:
        try:
            write_video(video_frames(r.log, m), episode.video_to)  # its contacts and end drawn
        except StorageError as e:  # the metrics are kept; the video is named as not written
            notes.append(str(e))
    result = {"metrics": m, "timings_s": r.timings_s, "end_reason": r.log.end_reason}
    return {**result, "note": "; ".join(notes)} if notes else result


# ---------------------------------------------------------------- workers


def _die_with_parent(parent: int, forked: bool) -> None:
    """End this worker as soon as the batch process that forked it is gone (a kill -9 runs no
    cleanup of the parent's): the kernel's parent-death signal on Linux, and a watchdog thread
    that looks every half second (other systems, and a parent that died before the first)."""
    if sys.platform == "linux" and forked:
        import ctypes

        try:  # PR_SET_PDEATHSIG = 1: SIGKILL when the forking thread's process ends
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass

    def alive() -> bool:  # a forked worker's parent is the batch; a fork server's child's is not
        if forked:
            return os.getppid() == parent
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass
        return True

    def watch() -> None:
        while alive():
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="simcrowd-parent-watch", daemon=True).start()


def _worker_main(
    conn: Connection, data_dir: str | None, parent: int, inherited: tuple[int, ...], forked: bool
) -> None:
    """A worker process: one torch thread, then episodes until told to stop (None).

    ``inherited``: descriptors the fork copied from the batch process that this worker must not
    hold (the parent's ends of every worker's pipe, the folder's lock): while a worker held them, a
    killed batch left it blocked in ``recv`` forever and the lock taken."""
    for fd in inherited:
        try:
            os.close(fd)
        except OSError:
            pass
    # Ctrl-C reaches the whole process group: the batch process stops the workers, each of them
    # printing a KeyboardInterrupt traceback would only bury its one line.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the batch's own handler is not the worker's
    _die_with_parent(parent, forked)
    import torch

    torch.set_num_threads(1)  # N workers on N cores: more threads each only oversubscribe
    try:
        conn.send(("ready", None))
        while (ep := conn.recv()) is not None:
            t0 = time.perf_counter()
            try:
                result: tuple[str, Any] = ("done", (run_one(ep, data_dir), time.perf_counter() - t0))
            except Exception:
                result = ("failed", (traceback.format_exc(), time.perf_counter() - t0))
            conn.send(result)
    except (BrokenPipeError, EOFError, ConnectionResetError):
        # The batch process is gone (killed): nobody to report to, and the next run redoes this episode.
        return


class _Worker:
    """One worker process with a pipe; the deadline starts when an episode is sent to a ready worker,
    so the worker's start-up (imports, ~1-2 s) never counts against the episode.

    ``inherited``: this process's descriptors a forked worker closes first (see ``_worker_main``);
    the pipe's parent end is added here. Ignored where workers do not fork (nothing is inherited)."""

    def __init__(self, ctx: Any, data_dir: str | None, inherited: tuple[int, ...] = ()) -> None:
        self.conn, child = ctx.Pipe()
        forked = ctx.get_start_method() == "fork"
        close = (*inherited, self.conn.fileno()) if forked else ()
        self.proc = ctx.Process(
            target=_worker_main, args=(child, data_dir, os.getpid(), close, forked), daemon=True
        )
        self.proc.start()
        child.close()
        self.ready = False
        self.episode: EpisodeSpec | None = None
        self.sent_at = 0.0
        self.group: deque[EpisodeSpec] = deque()  # what is left of the crowd group it is running

    def send(self, ep: EpisodeSpec) -> None:
        self.episode, self.sent_at = ep, time.perf_counter()
        self.conn.send(ep)

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()


# ---------------------------------------------------------------- progress


class Progress:
    """The bar: done/total, rate, ETA, and running success and collision rates of finished episodes."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar = tqdm(total=total, initial=initial, unit="ep", disable=not enabled, dynamic_ncols=True)
        self.n = self.success = self.collision = self.failed = 0

    def stored(self, metrics: list[dict[str, Any]]) -> None:
        """Count the episodes a resumed batch finds done, so the rates are over all of them."""
        for m in metrics:
            self._count(m)
        if metrics:
            self._show()

    def _count(self, m: dict[str, Any]) -> None:
        self.n += 1
        self.success += m.get("success", 0.0) == 1.0
        self.collision += m.get("collision", 0.0) == 1.0

    def add(self, status: str, result: dict[str, Any] | None) -> None:
        """Count one finished episode; the bar is drawn once for it (the rates and the count
        together), and the last episode's line is left to :meth:`close`, which draws it once."""
        if status == "done" and result is not None:
            self._count(result["metrics"])
        else:
            self.failed += 1
        self._show(refresh=False)
        if self.bar.total is not None and self.bar.n + 1 >= self.bar.total:
            self.bar.n += 1  # the final line: close() draws it
        else:
            self.bar.update(1)

    def close(self) -> None:
        """Draw the bar's final line, once, and end it."""
        self.bar.close()

    def _show(self, refresh: bool = True) -> None:
        n = max(self.n, 1)
        self.bar.set_postfix(
            success=f"{self.success / n:.0%}",
            collision=f"{self.collision / n:.0%}",
            failed=self.failed,
            refresh=refresh,
        )


# ---------------------------------------------------------------- runners


def _ray_episode(
    episode: EpisodeSpec, data_dir: str | None, plugins: tuple[list[str], bytes]
) -> dict[str, Any]:
    """One episode inside a Ray worker: one torch thread, as in the local workers; the batch's
    plugins resolved as in its own process (its import path first, then its registered plugins,
    unpickled only once the path finds their modules)."""
    import ray
    import torch

    torch.set_num_threads(1)
    adopt_import_path(plugins[0])
    adopt_plugins(ray.cloudpickle.loads(plugins[1]))
    return run_one(episode, data_dir)


_RAY_PROBE = """import sys, ray
ray.init(address=sys.argv[1], include_dashboard=False, log_to_driver=False, configure_logging=False)
ray.shutdown()
"""


def check_ray_address(address: str, timeout_s: float) -> None:
    """Refuse in one line, within ``timeout_s``, a Ray address that no cluster answers at: a TCP
    look at ``host:port`` first (a refused or unroutable port fails in milliseconds), then a
    connection from a child process, killed at the deadline: ``ray.init`` itself retries without
    end, and cannot be interrupted from Python."""
    import socket
    import subprocess

    deadline = time.monotonic() + timeout_s
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if sep and port.isdigit():
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
        except OSError as e:
            why = e.strerror or type(e).__name__
            raise ConfigError(f"ray: no cluster answers at {address} ({why})") from None
    try:
        subprocess.run(
            [sys.executable, "-c", _RAY_PROBE, address], capture_output=True, text=True, check=True,
            timeout=max(deadline - time.monotonic(), 0.1),
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        raise ConfigError(
            f"ray: the cluster at {address} did not answer within {timeout_s:g} s "
            "(--ray-connect-timeout / ray_connect_timeout_s)"
        ) from None
    except subprocess.CalledProcessError as e:
        lines = [ln for ln in (e.stderr or "").splitlines() if ln.strip()]
        raise ConfigError(
            f"ray: cannot connect to the cluster at {address} ({lines[-1] if lines else e})"
        ) from None


def run_ray(
    todo: list[EpisodeSpec],
    n_workers: int,
    data_dir: str | os.PathLike[str] | None,
    timeout_s: float | None,
    address: str | None,
    record: Any,
) -> None:
    """The episodes as Ray tasks, at most ``n_workers`` in flight (so a task's clock starts about
    when it runs); a task past ``timeout_s`` is cancelled and stored as failed, a task whose worker
    died is stored as failed. ``address`` is checked first by :func:`check_ray_address`."""
    import ray  # lazily: only this backend needs it

    started = not ray.is_initialized()
    if started:
        try:
            # A cluster's workers do not inherit this process's environment: hand them the kernel
            # pins (simcrowd/core/kernels.py), so they compute the floats a local run does.
            ray.init(address=address, num_cpus=None if address else n_workers, include_dashboard=False,
                     log_to_driver=False, configure_logging=False,
                     runtime_env={"env_vars": kernel_pins()})  # fmt: skip
        except Exception as e:  # an unreachable address, a broken install: one line, not a traceback
            raise ConfigError(
                f"ray: cannot start or reach the cluster at {address or 'local'} ({e})"
            ) from None
    task = ray.remote(num_cpus=1, max_retries=0)(_ray_episode)
    path, registered = runtime_plugins()
    plugins = (path, ray.cloudpickle.dumps(registered))
    root = None if data_dir is None else str(Path(data_dir).resolve())
    # Grouped, a Ray worker often gets an episode of a (scenario, seed) it ran a moment ago.
    queue = [ep for group in by_crowd(todo) for ep in group]
    pending: dict[Any, tuple[EpisodeSpec, float]] = {}
    try:
        while queue or pending:
            while queue and len(pending) < n_workers:
                ep = queue.pop(0)
                pending[task.remote(ep, root, plugins)] = (ep, time.perf_counter())
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                ep, t0 = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as e:  # the episode raised: its traceback
                    record(ep, "failed", time.perf_counter() - t0, None, str(e))
                except ray.exceptions.RayError as e:  # the worker died, the node went away
                    record(ep, "failed", time.perf_counter() - t0, None, f"ray worker failed: {e}")
                else:
                    record(ep, "done", time.perf_counter() - t0, result, None)
            if timeout_s is not None:
                now = time.perf_counter()
                for ref, (ep, t0) in list(pending.items()):
                    if now - t0 > timeout_s:
                        ray.cancel(ref, force=True)
                        pending.pop(ref)
                        record(ep, "failed", now - t0, None, f"timed out after {timeout_s:g} s")
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def run_inline(todo: list[EpisodeSpec], data_dir: str | os.PathLike[str] | None, record: Any) -> None:
    import torch

    # One thread, as in the workers and on Ray: torch's sums depend on the thread count, and an
    # episode must give the same numbers wherever it runs.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _run_each(todo, data_dir, record)
    finally:
        torch.set_num_threads(threads)


def _run_each(todo: list[EpisodeSpec], data_dir: str | os.PathLike[str] | None, record: Any) -> None:
    for ep in (ep for group in by_crowd(todo) for ep in group):
        t0 = time.perf_counter()
        try:
            result = run_one(ep, data_dir)
        except Exception:
            record(ep, "failed", time.perf_counter() - t0, None, traceback.format_exc())
        else:
            record(ep, "done", time.perf_counter() - t0, result, None)


def run_pool(
    todo: list[EpisodeSpec],
    n_workers: int,
    data_dir: str | os.PathLike[str] | None,
    timeout_s: float | None,
    record: Any,
    inherited: tuple[int, ...] = (),
) -> None:
    """Own worker processes rather than a ProcessPoolExecutor: an executor can neither kill one hung
    worker nor say which episode killed a broken pool (it fails every pending future).

    ``inherited``: descriptors of this process (the folder's lock) that no worker may keep open.
    On an exception (Ctrl-C, SIGTERM, a store that cannot be written) the workers are killed at
    once: they hold nothing of the batch's, and their episodes are run again by the next run."""
    # On Linux workers fork from this process, which has imported the simulator already: a worker
    # starts in milliseconds, where a fork server first spends ~4 s importing torch and MuJoCo again
    # (2-worker speed-up on 30 short episodes 1.62x -> 1.93x). Forking after torch is safe here
    # because each worker runs torch on one thread, so no OpenMP pool inherited mid-use is touched.
    if sys.platform == "linux":
        ctx = multiprocessing.get_context("fork")
    else:  # macOS's fork is unsafe with system frameworks loaded
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["simcrowd.simulation.episode"])
    dd = None if data_dir is None else str(data_dir)
    groups = deque(deque(g) for g in by_crowd(todo))
    pool: list[_Worker] = []

    def spawn() -> _Worker:  # closes the lock and every other worker's pipe end too
        return _Worker(ctx, dd, (*inherited, *(w.conn.fileno() for w in pool if not w.conn.closed)))

    def left() -> bool:
        return bool(groups) or any(w.group for w in pool)

    def next_episode(w: _Worker) -> EpisodeSpec | None:
        """The rest of the worker's group first (its counterfactual is in the worker's cache), then a
        new group; once none is new, the last episode of the longest group left (the others' work)."""
        if not w.group:
            if groups:
                w.group = groups.popleft()
            else:
                donor = max(pool, key=lambda o: len(o.group))
                return donor.group.pop() if donor.group else None
        return w.group.popleft()

    for _ in range(min(n_workers, len(todo))):
        pool.append(spawn())
    finished = False
    try:
        while left() or any(w.episode is not None for w in pool):
            for w in pool:
                if w.ready and w.episode is None and (ep := next_episode(w)) is not None:
                    w.send(ep)
            timeout = None
            if timeout_s is not None:
                busy = [w.sent_at + timeout_s for w in pool if w.episode is not None]
                timeout = max(min(busy) - time.perf_counter(), 0.0) if busy else None
            wait([w.conn for w in pool] + [w.proc.sentinel for w in pool], timeout)
            dead: set[int] = set()
            for i, w in enumerate(pool):
                replace = False
                if w.conn.poll():
                    try:
                        kind, payload = w.conn.recv()
                    except (EOFError, OSError):
                        kind, payload = "died", None
                    if kind == "ready":
                        w.ready = True
                    elif kind in ("done", "failed") and w.episode is not None:
                        ep, w.episode = w.episode, None
                        if kind == "done":
                            record(ep, "done", payload[1], payload[0], None)
                        else:
                            record(ep, "failed", payload[1], None, payload[0])
                    else:
                        replace = True
                elif not w.proc.is_alive():
                    replace = True
                elif w.episode is not None and timeout_s is not None:
                    if time.perf_counter() - w.sent_at >= timeout_s:
                        why = f"timed out: still running after {timeout_s:g} s; the worker was killed"
                        record(w.episode, "failed", time.perf_counter() - w.sent_at, None, why)
                        w.episode = None
                        replace = True
                if replace:
                    w.kill()
                    if w.episode is not None:
                        code = w.proc.exitcode
                        why = f"the worker process died (exit code {code}) running this episode"
                        record(w.episode, "failed", time.perf_counter() - w.sent_at, None, why)
                    elif not w.ready:  # died starting up: respawning would loop forever
                        raise SimCrowdError(f"a batch worker failed to start (exit code {w.proc.exitcode})")
                    dead.add(i)
            # A dead worker is replaced only while there is work left for it; the new one takes
            # over what was left of its group.
            for i in dead:
                if left():
                    rest = pool[i].group
                    pool[i] = spawn()
                    pool[i].group = rest
            pool = [w for i, w in enumerate(pool) if i not in dead or not w.conn.closed]
        finished = True
    finally:
        for w in pool:
            if finished and w.proc.is_alive() and w.episode is None and w.ready:
                try:
                    w.conn.send(None)
                except OSError:
                    pass
        for w in pool:
            if finished:
                w.proc.join(2)
            w.kill()
