"""The ``simcrowd`` command line: every command has --help, bad input exits 2 with one line."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from simcrowd.core.errors import ConfigError, ScenarioError, SimCrowdError, StorageError, UnknownNameError
from simcrowd.core.paths import check_output_path, write_whole

if TYPE_CHECKING:  # imported lazily at run time: `simcrowd --help` stays fast
    from simcrowd.simulation.scenario import Scenario


def _count(lo: int, hi: int | None = None, *, hi_text: str | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi], refused by argparse (exit 2, one line) otherwise."""
    expected = f"an integer of at least {lo}"
    if hi is not None:
        expected = f"an integer from {lo} to {hi_text or hi}"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, found {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected {expected}, found {v}")
        return v

    return parse


def _seed() -> Callable[[str], int]:
    from simcrowd.simulation.scenario import MAX_SEED

    return _count(0, MAX_SEED, hi_text="2**63 - 1")


def _positive(unit: str) -> Callable[[str], float]:
    """An argparse type: a finite positive number of ``unit``."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"expected a positive number of {unit}, found {text!r}")
        return v

    return parse


_seconds = _positive("seconds")


# What matplotlib writes (a plot path ending otherwise fails only after the work that draws it).
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def _plot_path(path: str | None, what: str) -> Path | None:
    """``--plot``'s file, checked before the work that draws it; None when not asked for."""
    return None if path is None else check_output_path(path, what, suffixes=PLOT_SUFFIXES)


def _folder(p: Path, what: str) -> Path:
    """A folder for outputs, made if missing and writable, checked before the work that fills it."""
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{p}: the folder for the {what} is a file")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{p}: cannot make the folder for the {what} ({e.strerror})") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise ConfigError(f"{p}: cannot write the {what} into this folder (permission denied)")
    return p


def _in_file(scenario: Scenario, e: ScenarioError) -> ScenarioError:
    """``e`` naming the scenario's file (its errors from the runner name the stem, or nothing)."""
    msg, where = str(e), str(scenario.path or scenario.name)
    msg = msg.removeprefix(f"{scenario.name}: ")
    return ScenarioError(msg if msg.startswith(f"{where}: ") else f"{where}: {msg}")


def _threads(n: int) -> None:
    import torch

    torch.set_num_threads(n)


def cmd_train(args: argparse.Namespace) -> int:
    from simcrowd.prediction.predictors.social_pec import model_config
    from simcrowd.prediction.training import TrainConfig, train

    _threads(args.threads)
    cfg = TrainConfig(
        fold=args.fold,
        epochs=args.epochs,
        seed=args.seed,
        max_minutes=args.max_minutes,
        flip=not args.no_flip,
        model=model_config(args.model),
    )
    # Checked (and its folder made) before training, not when the first epoch's checkpoint is written.
    out = check_output_path(
        args.out or f"social_pec_{args.fold}.safetensors", "checkpoint", suffixes=(".safetensors",)
    )
    summary = train(cfg, args.data, out, progress=not args.quiet)
    print(json.dumps(summary, indent=2))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from simcrowd.prediction.data import load_split, subset_windows
    from simcrowd.prediction.predictors.checkpoint import read_checkpoint
    from simcrowd.prediction.training import TrainConfig, calibrate_checkpoint

    _threads(args.threads)
    cfg = TrainConfig(fold=args.fold)
    if args.keep_sample_scale and args.scales:
        raise ConfigError("--scales and --keep-sample-scale: give one or the other")
    if args.laws_only and (args.scales or args.joint_noise is not None):
        raise ConfigError("--laws-only keeps the calibration: it takes neither --scales nor --joint-noise")
    bad = [v for v in args.scales or () if not (math.isfinite(v) and v > 0)]
    if bad:  # before the fit, not after it
        raise ConfigError(f"--scales: expected positive finite scales, found {bad[0]}")
    trained = read_checkpoint(args.weights)[1].get("train", {}).get("fold")
    if trained is not None and trained != cfg.fold:  # another fold's validation split holds its test scene
        raise ConfigError(
            f"{args.weights}: --fold {cfg.fold}: this checkpoint was trained on fold {trained!r}; "
            f"calibrate it on its own fold's validation split (--fold {trained})"
        )
    val_all = load_split(args.data, cfg.fold, "val")  # the validation split only, never a test fold
    scale, table, cov = calibrate_checkpoint(
        args.weights,
        subset_windows(val_all, cfg.val_windows),
        scales=None if args.keep_sample_scale else tuple(args.scales or cfg.sample_scales),
        seed=args.seed,
        progress=not args.quiet,
        cov_windows=val_all,
        n_samples=args.samples,
        method=args.method,
        isotropic=args.isotropic,
        joint_noise=None if args.joint_noise is None else tuple(args.joint_noise),
        laws_only=args.laws_only,
    )
    print(json.dumps({"sample_scale": scale, "calibration": table, "cov_calibration": cov}, indent=2))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from simcrowd.prediction.evaluation import evaluate, format_evaluation, plot_regions, plot_reliability

    _threads(args.threads)
    # A bad path fails before the long evaluation.
    plot_path = _plot_path(args.plot, "reliability plot")
    if args.weights is not None and not Path(args.weights).exists():  # before the progress bar starts
        raise ConfigError(f"{args.weights}: --weights: no such checkpoint file or folder")
    result = evaluate(
        args.data,
        folds=args.fold,
        predictors=args.predictor,
        n_samples=args.samples,
        seed=args.seed,
        weights=args.weights,
        precision=args.precision,
        inference=args.inference,
        workers=args.workers,
        progress=not args.quiet,
    )
    if plot_path is not None:
        plot_reliability(result, plot_path)
        regions_path = plot_regions(
            result, plot_path.with_name(f"{plot_path.stem}-regions{plot_path.suffix}")
        )
    print(json.dumps(result, indent=2) if args.json else format_evaluation(result))
    if plot_path is not None and not args.json:
        print(f"reliability plots: {plot_path}, {regions_path}")
    return 0


def _json_safe(x: object) -> object:
    """Strict JSON: NaN and infinities (a metric with no data, no pedestrian ever near) become null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    return x


def cmd_run(args: argparse.Namespace) -> int:
    from simcrowd.simulation.checks import check_forecast_clock
    from simcrowd.simulation.episode import run_episode
    from simcrowd.simulation.factories import episode_planner, episode_predictor
    from simcrowd.simulation.feasibility import add_avoidability
    from simcrowd.simulation.metrics import episode_outcome, format_metrics
    from simcrowd.simulation.planners import option_texts, parse_options
    from simcrowd.simulation.record import video_frames
    from simcrowd.simulation.scenario import DEFAULT_SCENARIO, load_scenario
    from simcrowd.viz.recording import viewer_command
    from simcrowd.viz.video import check_video_path, frames_path, save_frames, write_video

    _threads(args.threads)
    # Everything the episode needs is checked before it starts: options, then every output path.
    try:
        check_forecast_clock(args.forecast_clock)
    except UnknownNameError as e:
        raise ConfigError(f"--forecast-clock: {e}") from None
    options = parse_options(args.planner, option_texts(args.option or []))
    scenario = load_scenario(args.scenario or DEFAULT_SCENARIO)
    if args.record is not None:
        check_output_path(args.record, "recording", suffixes=(".rrd",))
    video = check_video_path(args.video) if args.video else None
    if args.json_out:
        check_output_path(args.json_out, "JSON result")
    else:
        _folder(Path("runs"), "JSON results")  # the default file goes there
    _distinct_outputs({"--record": args.record, "--json-out": args.json_out, "--video": args.video})
    planner = episode_planner(args.planner, scenario, **options)
    try:
        predictor = episode_predictor(args.predictor, scenario)
    except ScenarioError as e:
        raise _in_file(scenario, e) from None
    try:
        result = run_episode(
            scenario,
            planner,
            predictor,
            seed=args.seed,
            data_dir=args.data,
            record=args.record,
            n_samples=args.samples,
            progress=not args.quiet,
            forecast_clock=args.forecast_clock,
        )
    except ScenarioError as e:
        raise _in_file(scenario, e) from None
    except (SimCrowdError, KeyboardInterrupt):
        raise
    except Exception as e:  # the episode itself failed (a planner or predictor raised): say so, exit 1
        print(f"{scenario.name}  planner={args.planner}  predictor={args.predictor}")
        print(f"ended  error: {type(e).__name__}: {e}")
        if args.record and Path(args.record).is_file():
            print(f"recording of what ran: {args.record} (open with: {viewer_command(args.record)})")
        return 1
    add_avoidability(result, scenario)
    outcome = episode_outcome(result.metrics, result.log.end_reason)
    out = {
        "scenario": result.scenario,
        "planner": result.planner,
        "predictor": result.predictor,
        "seed": result.seed,
        "forecast_clock": args.forecast_clock,
        "predictor_calls": result.predictor_calls,
        "end": result.log.end_reason,
        "outcome": outcome,
        "metrics": _json_safe(result.metrics),
        "timings_s": result.timings_s,
        "wall_s": result.wall_s,
    }
    if result.recording_error is not None:
        out["recording_error"] = result.recording_error
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(
            f"{result.scenario}  planner={result.planner}  predictor={result.predictor}  seed={result.seed}"
        )
        print(f"ended  {outcome}")
        print(format_metrics(result.metrics))
        if args.record and result.recording_error is None:
            print(f"recording: {args.record} (open with: {viewer_command(args.record)})")
    clock_suffix = "" if args.forecast_clock == "control" else f"_{args.forecast_clock}"  # both kept
    json_out = Path(
        args.json_out
        or f"runs/{result.scenario}_{result.planner}_{result.predictor}_s{result.seed}{clock_suffix}.json"
    )
    json_out.parent.mkdir(parents=True, exist_ok=True)
    frames = video_frames(result.log, result.metrics)  # kept for `simcrowd render`, which redraws it
    failed: list[str] = []  # what could not be written (a full disk): said after what could
    # One frames file per run: a recording has its own beside it (run_episode wrote it), which the
    # result names; without one, the frames go beside the result. The result records the file
    # relative to its own folder, so render finds it from any folder.
    beside_recording = frames_path(args.record) if args.record else None
    if beside_recording is not None and result.recording_error is None and beside_recording.is_file():
        out["frames"] = _relative_to(beside_recording, json_out.parent)
    else:
        try:
            out["frames"] = _relative_to(save_frames(frames, frames_path(json_out)), json_out.parent)
        except StorageError as e:
            failed.append(str(e))
    try:
        write_whole(json_out, (json.dumps(out, indent=2) + "\n").encode(), "JSON result")
        if not args.json:
            print(f"metrics: {json_out}")
    except StorageError as e:
        failed.append(f"{e} (the metrics are printed above)")
    if video is not None:
        try:
            write_video(frames, video)
            if not args.json:
                print(f"video: {video}")
        except StorageError as e:
            failed.append(str(e))
    if result.recording_error is not None:
        failed.insert(0, result.recording_error)
    for line in failed:
        print(f"simcrowd: error: {line}", file=sys.stderr)
    return 1 if failed else 0


def _relative_to(path: Path, folder: Path) -> str:
    """``path`` as seen from ``folder`` (absolute where no relative path leads there)."""
    try:
        return os.path.relpath(path.resolve(), folder.resolve())
    except ValueError:  # another drive (Windows)
        return str(path.resolve())


def _distinct_outputs(paths: dict[str, str | None]) -> None:
    """Refuse, before the episode, two outputs of one run that name the same file (one would be
    written over the other), or one that names the frames file kept beside another."""
    from simcrowd.viz.video import frames_path

    seen: dict[Path, str] = {}
    for option, path in paths.items():
        if path is None:
            continue
        p = Path(path).resolve()
        if p in seen:
            raise ConfigError(f"{option} {path}: the same file as {seen[p]}; give each output its own path")
        seen[p] = option
    for option, path in paths.items():
        if path is not None and option != "--video":
            beside = frames_path(path).resolve()
            if beside in seen:
                raise ConfigError(
                    f"{seen[beside]} {beside.name}: the frames file kept beside {option} {path}; "
                    "give it another name"
                )


def cmd_render(args: argparse.Namespace) -> int:
    from simcrowd.viz.video import check_video_path, frames_path, load_frames, video_beside, write_video

    src = Path(args.episode)
    video = check_video_path(args.video or video_beside(src))  # by default beside what it draws
    if src.suffix == ".json":
        try:
            saved = json.loads(src.read_text(encoding="utf-8")).get("frames")
        except (OSError, ValueError, AttributeError) as e:
            raise ConfigError(f"{src}: not a run result of `simcrowd run` ({e})") from None
        # The result names its frames relative to its own folder (beside it, or beside the run's
        # recording); results of earlier releases named them relative to where the run was made,
        # with the file beside the result. Found from any folder either way.
        where = frames_path(src)
        if saved:
            where = src.parent / saved
            if not where.is_file() and not Path(saved).is_absolute():
                where = src.parent / Path(saved).name
    elif src.suffix == ".rrd":
        where = frames_path(src)
    elif src.name.endswith(".frames.npz"):
        where = src
    else:
        raise ConfigError(f"{src}: expected a recording (.rrd), a run result (.json) or a .frames.npz file")
    n = write_video(load_frames(where), video, speed=args.speed)
    print(f"video: {video} ({n} frames)")
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    from simcrowd.tooling.batch import check_batch, load_study, run_batch
    from simcrowd.tooling.batch.run import CONFIRM_OVER_H, estimate_batch, estimate_text

    if args.confirm_over is None:
        args.confirm_over = CONFIRM_OVER_H

    _threads(1)
    study = load_study(args.study)
    out = args.out or str(Path("runs") / "studies" / study.name)
    given = {
        "workers": args.workers, "data_dir": args.data, "episode_timeout_s": args.timeout,
        "backend": args.backend, "recordings": args.record, "videos": args.video,
        "ray_connect_timeout_s": args.ray_connect_timeout,
    }  # fmt: skip
    if args.address is not None and args.backend != "ray":
        raise ConfigError("--address: a Ray cluster's address, for --backend ray (the local pool has none)")
    n = check_batch(study, out, **given)  # validated whole, as run_batch does first
    est = estimate_batch(study, out, workers=args.workers, episodes=n)
    cost = estimate_text(est, args.workers)
    if args.check:  # and nothing run (a Ray cluster that does not answer is not valid either)
        if args.backend == "ray" and args.address is not None:
            from simcrowd.tooling.batch.executors import check_ray_address

            check_ray_address(args.address, args.ray_connect_timeout)
        print(f"{study.name}: valid; {cost} (results would go to {out})")
        return 0
    if est["wall_s"] > args.confirm_over * 3600 and not args.yes:  # before the expansion, the folder
        raise ConfigError(
            f"{study.name}: {cost}: over the {args.confirm_over:g} h of --confirm-over; pass --yes to run it"
        )
    summary = run_batch(
        study, out, progress=not args.quiet, address=args.address,
        announce=lambda: print(f"{study.name}: {cost}", file=sys.stderr), **given,
    )  # fmt: skip  # the cost said once the Ray cluster, if any, has answered
    print(json.dumps(summary, indent=2))
    return 1 if summary["failed"] or summary["outputs_not_written"] else 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    from simcrowd.tooling.benchmark import SUITES, run_benchmark

    _threads(1)
    if args.address is not None and args.backend != "ray":
        raise ConfigError("--address: a Ray cluster's address, for --backend ray (the local pool has none)")
    label = args.suite if args.suite in SUITES else Path(args.suite).stem
    out = args.out or str(Path("runs") / "benchmark" / label)
    result = run_benchmark(
        args.planner, out, suite=args.suite, workers=args.workers, data_dir=args.data,
        progress=not args.quiet, episode_timeout_s=args.timeout, backend=args.backend,
        address=args.address,
    )  # fmt: skip
    meta, rep = result["meta"], result["report"]
    print(rep["table"], end="")
    ran = ", ".join(f"{p} {n}" for p, n in result["episodes"].items() if p in args.planner)
    print(
        f"\n{meta['suite']} suite {meta['suite_version']}, simcrowd {meta['code_version']}: "
        f"{result['total']} episodes ({ran}), {result['skipped']} already stored and reused, "
        f"{result['done']} run, {result['failed']} failed"
    )
    for name, path in rep["paths"].items():
        if path is not None:
            print(f"{name}: {path}")
    return 1 if result["failed"] else 0


def cmd_report(args: argparse.Namespace) -> int:
    from simcrowd.tooling.report import report

    result = report(args.outdir)
    if result["progress"]:  # first: the table below is of a study not yet whole
        print(f"note: {result['progress']}")
    print(result["table"], end="")
    for note in result["skipped"]:
        print(f"skipped: {note}")
    for name, path in result["paths"].items():
        if path is not None:
            print(f"{name}: {path}")
    return 0


def cmd_crowd_validate(args: argparse.Namespace) -> int:
    from simcrowd.simulation.crowd.validation import (
        ROBOT_SCENARIOS,
        TEST_SCENES,
        format_robot_table,
        format_validation,
        plot,
        validate,
        validate_robot,
    )
    from simcrowd.simulation.scenario import CROWD_MODELS

    _threads(args.threads)
    plot_path = _plot_path(args.plot, "plot")
    dynamics_plot = _plot_path(args.dynamics_plot, "dynamics plot")
    if dynamics_plot is not None and not args.dynamics_seeds:
        raise ConfigError("--dynamics-plot: the pedestrian dynamics are skipped (--dynamics-seeds 0)")
    for d in args.density or ():
        if not 0 < d < 5.4:
            raise ConfigError(f"--density: expected a density in (0, 5.4) ped/m^2, found {d:g}")
    for w in args.width or ():
        if not 0.3 <= w <= 4.0:
            raise ConfigError(f"--width: expected a bottleneck width in [0.3, 4] m, found {w:g}")
    result = validate(
        data_dir=args.data,
        scenes=args.scene or TEST_SCENES,
        models=args.model or CROWD_MODELS,
        progress=not args.quiet,
    )
    if args.robot_seeds:
        seeds = range(args.robot_seeds)
        result["robot"] = validate_robot(
            scenarios=ROBOT_SCENARIOS, seeds=seeds, data_dir=args.data, progress=not args.quiet
        )
    if args.dynamics_seeds:
        from simcrowd.prediction.predictors.registry import SocialPEC
        from simcrowd.simulation.crowd.dynamics import DENSITIES, WIDTHS_M, pedestrian_dynamics

        result["dynamics"] = pedestrian_dynamics(
            net=SocialPEC.load(fold="all").net,
            densities=args.density or DENSITIES,
            widths_m=args.width or WIDTHS_M,
            seeds=range(args.dynamics_seeds),
        )
    if plot_path is not None:
        plot(result, plot_path)
    if dynamics_plot is not None:
        from simcrowd.simulation.crowd.dynamics import plot_dynamics

        plot_dynamics(result["dynamics"], dynamics_plot)
    if args.json:
        print(json.dumps(_json_safe({k: v for k, v in result.items() if k != "histograms"}), indent=2))
    else:
        print(format_validation(result))
        if args.robot_seeds:
            print(f"\nthe reactive crowd, a robot walking straight through it ({args.robot_seeds} seeds):")
            print(format_robot_table(result["robot"]))
        if args.dynamics_seeds:
            from simcrowd.simulation.crowd.dynamics import format_dynamics

            print(f"\nthe reactive crowd against pedestrian dynamics ({args.dynamics_seeds} seeds):")
            print(format_dynamics(result["dynamics"]))
        for p in (plot_path, dynamics_plot):
            if p is not None:
                print(f"plot: {p}")
    return 0


def cmd_data_check(args: argparse.Namespace) -> int:
    from simcrowd.prediction.data import check_data, resolve_data_dir, scene_files

    counts = check_data(args.dir)
    root = resolve_data_dir(args.dir)
    print(f"{root}: all {len(scene_files(root))} scene files read")
    print(f"{'fold':<6} {'split':<5} {'windows':>8} {'pedestrian-windows':>19}")
    for c in counts:
        verdict = "OK" if c.ok else f"expected {c.expected[0]} / {c.expected[1]}"
        print(f"{c.fold:<6} {c.split:<5} {c.n_windows:>8} {c.n_peds:>19}  {verdict}")
    bad = [c for c in counts if not c.ok]
    if bad:
        print(
            f"{len(bad)} of {len(counts)} splits differ from the standard copy's counts "
            "(a partial, trimmed or other copy of ETH/UCY)"
        )
        return 1
    print(f"OK: all {len(counts)} splits hold the standard copy's windows")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from simcrowd.simulation.scenario import list_scenarios, scenario_names

    rows = list_scenarios(args.tag)
    if args.tag is not None and not rows:
        known = {t for sc in list_scenarios() for t in sc.tags}
        raise UnknownNameError("scenario tag", args.tag, known)
    examples = set(scenario_names())
    suite = [s for s in rows if s.name not in examples] if args.tag is None else []
    width = max((len(s.name) for s in rows), default=4)
    for s in rows:
        if args.tag is not None or s.name in examples:
            print(f"{s.name:<{width}}  {','.join(s.tags):<40}  {s.description}")
    if suite:
        print(f"... and {len(suite)} scenarios of the benchmark suite: simcrowd scenarios list --tag suite")
    return 0


def cmd_scenarios_check(args: argparse.Namespace) -> int:
    from simcrowd.simulation.feasibility import check_scenario
    from simcrowd.simulation.scenario import load_scenario, scenario_names

    _threads(1)
    scenarios = [load_scenario(n) for n in args.names or scenario_names()]  # bad names fail first
    width = max(len(s.name) for s in scenarios)
    rows: list[object] = []
    problems: list[str] = []
    for sc in scenarios:
        where = sc.path or sc.name
        try:
            r = check_scenario(sc, data_dir=args.data)
        except SimCrowdError as e:  # one broken scenario does not hide the others
            msg = str(e)  # named once: the runner's errors start with the scenario's name
            while msg.startswith(f"{sc.name}: "):
                msg = msg.removeprefix(f"{sc.name}: ")
            rows.append({"scenario": sc.name, "file": str(where), "feasible": False, "error": msg})
            problems.append(f"{where}: {msg}")
            if not args.json:
                print(f"{sc.name:<{width}}  ERROR  {msg}", flush=True)
            continue
        rows.append(_json_safe(r.to_dict()))
        if not args.json:
            print(f"{sc.name:<{width}}  {r.summary()}", flush=True)
        if not r.feasible:
            est = "; crowd estimated with the robot standing at its start" if r.crowd_estimated else ""
            problems.append(
                f"{where}: no contact-free way to the goal from t = {r.blocked_from_s:.1f} s "
                f"({r.explain()}{est})"
            )
    if args.json:
        print(json.dumps(rows, indent=2))
    for line in problems:
        print(line, file=sys.stderr)
    return 2 if problems else 0


class _Parser(argparse.ArgumentParser):
    """Usage errors in one line, like every other error (``--help`` still shows the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="simcrowd", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    pred = sub.add_parser("predict", help="train and evaluate trajectory predictors on ETH/UCY")
    psub = pred.add_subparsers(dest="predict_command", required=True)

    common = _Parser(add_help=False)
    common.add_argument("--data", help="ETH/UCY folder (default: $SIMCROWD_DATA)")
    common.add_argument("--seed", type=_seed(), default=0, help="random seed (default 0)")
    common.add_argument("--threads", type=_count(1, 256), default=1, help="torch threads (default 1)")
    common.add_argument("--quiet", action="store_true", help="no progress bar")

    t = psub.add_parser("train", parents=[common], help="train Social-PEC on one leave-one-out fold")
    t.add_argument("--fold", required=True, help="eth, hotel, univ, zara1, zara2, or all (every scene)")
    t.add_argument("--epochs", type=_count(1, 100_000), default=150, help="epochs (default 150, the paper's)")
    t.add_argument(
        "--max-minutes",
        type=_positive("minutes"),
        default=None,
        help="stop after the epoch that crosses this (minutes)",
    )
    t.add_argument("--no-flip", action="store_true", help="no mirror augmentation (the paper's recipe)")
    t.add_argument(
        "--model",
        default="residual-r4",
        help="named model configuration: 'paper', or 'residual-r4' (default; see the README)",
    )
    t.add_argument("--out", help="checkpoint path (default social_pec_FOLD.safetensors)")
    t.set_defaults(func=cmd_train)

    c = psub.add_parser(
        "calibrate",
        parents=[common],
        help="fit a checkpoint's sampling scale and covariance calibration on the validation split",
    )
    c.add_argument("--fold", required=True, help="the fold the checkpoint was trained for")
    c.add_argument("--weights", required=True, help="checkpoint to rewrite (weights kept bit for bit)")
    c.add_argument("--scales", type=float, nargs="+", help="candidate scales (default 0.75 1 1.25 1.5 2)")
    c.add_argument(
        "--keep-sample-scale",
        action="store_true",
        help="keep the checkpoint's sampling scale; fit only the covariance calibration",
    )
    c.add_argument(
        "--method",
        choices=("nll", "conformal"),
        default="nll",
        help="covariance fit: per-step maximum likelihood (default) or split-conformal 2-sigma radius",
    )
    c.add_argument("--isotropic", action="store_true", help="one scale per step, not one per ego axis")
    c.add_argument(
        "--laws-only",
        action="store_true",
        help="keep the sampling scale and covariance calibration; fit only the error laws around them "
        "(Student-t, conformal, the K-sample mixture's spread)",
    )
    c.add_argument(
        "--joint-noise",
        type=float,
        nargs=3,
        metavar=("CORR", "METRES", "M_PER_S"),
        help="sampling noise correlated across pedestrians (SocialPECConfig.noise_corr*); default: keep",
    )
    c.add_argument(
        "--samples", type=_count(3), default=20, help="samples for the sampled form's fit (default 20)"
    )
    c.set_defaults(func=cmd_calibrate)

    e = psub.add_parser(
        "evaluate", parents=[common], help="best-of-K ADE/FDE, NLL, COL and calibration on test folds"
    )
    e.add_argument(
        "--fold", action="append", help="eth, hotel, univ, zara1, zara2 or all (repeatable; default all)"
    )
    e.add_argument(
        "--predictor",
        action="append",
        help="social-pec, social-pec-t, social-pec-conformal, cv, cv-heading, cv-speed, an installed "
        "predictor or package.module:attr "
        "(repeatable; default social-pec)",
    )
    e.add_argument(
        "--samples",
        type=int,
        default=20,
        help="samples per pedestrian for best-of-K, COL and the sampled calibration (default 20)",
    )
    e.add_argument(
        "--weights",
        help="Social-PEC checkpoint for every fold, or a folder of social_pec_FOLD.safetensors "
        "(default: the shipped ones)",
    )
    e.add_argument(
        "--precision",
        default="fp32",
        help="Social-PEC's convolutions: fp32 (default, as trained), bf16, or bf16-samples (bf16 in the "
        "sampled forecasts only)",
    )
    e.add_argument(
        "--inference",
        default="compiled",
        help="Social-PEC's kernels: compiled (default; faster, within eager's own rounding) or eager",
    )
    e.add_argument(
        "--workers",
        type=_count(1, 256),
        default=1,
        help="worker processes of one thread each (the numbers of one process on one thread; default 1)",
    )
    e.add_argument("--json", action="store_true", help="print JSON instead of a table")
    e.add_argument(
        "--plot", metavar="PATH.png", help="write a reliability diagram (nominal vs empirical coverage)"
    )
    e.set_defaults(func=cmd_evaluate)

    r = sub.add_parser("run", help="run one episode headless, print its metrics, optionally record it")
    r.add_argument(
        "scenario",
        nargs="?",
        help="shipped scenario name or a .toml file (default: circle-10, no data needed)",
    )
    r.add_argument(
        "--planner",
        default="go-to-goal",
        help="go-to-goal (default), stand-still, stop-and-wait, orca, dwa, social-force, mpc, mpc-mean, "
        "mpc-ipopt; or a plugin: an installed planner's name, or package.module:attr",
    )
    r.add_argument(
        "--option", action="append", metavar="KEY=VALUE",
        help="a planner option, repeatable (e.g. --option delta=0.01 --option horizon=30)",
    )  # fmt: skip
    r.add_argument(
        "--predictor",
        default="social-pec",
        help="social-pec (default), social-pec-t, social-pec-conformal (its Student-t and conformal "
        "error laws), cv, cv-heading, cv-speed, oracle; or a plugin: an installed "
        "predictor's name, or package.module:attr",
    )
    r.add_argument("--seed", type=_seed(), default=None, help="episode seed (default: the scenario's)")
    r.add_argument(
        "--samples", type=_count(0, 1000), default=None, help="forecast samples (default: the planner's)"
    )
    r.add_argument(
        "--forecast-clock", default="control",
        help="control (default): a forecast at every control step; ticks: one per 0.4 s crowd tick, "
        "shifted to the present in between (fewer forecasts, a slightly different closed loop; the "
        "oracle, which reads the recording, is asked at every step on either clock)",
    )  # fmt: skip
    r.add_argument("--record", help="write a rerun recording (.rrd) of the episode")
    r.add_argument("--video", metavar="OUT.mp4|OUT.gif", help="write a top-down video of the episode")
    r.add_argument("--json", action="store_true", help="print JSON instead of a table")
    r.add_argument(
        "--json-out",
        help="where to write the JSON result (default runs/SCENARIO_PLANNER_PREDICTOR_sSEED.json, "
        "_ticks before .json on the ticks clock)",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--data", help="ETH/UCY folder for replayed scenes (default: $SIMCROWD_DATA)")
    r.add_argument("--threads", type=_count(1, 256), default=1, help="torch threads (default 1)")
    r.set_defaults(func=cmd_run)

    b = sub.add_parser("batch", help="run a study's episodes into OUT/results.sqlite (resumable)")
    b.add_argument("study", help="a study file (.toml), e.g. scenarios/studies/risk-sweep.toml")
    b.add_argument("--out", help="output folder (default runs/studies/STUDY)")
    b.add_argument("--workers", type=_count(1, 256), default=1, help="worker processes (default 1)")
    b.add_argument("--timeout", type=_seconds, default=None, help="per-episode wall-clock limit in seconds")
    b.add_argument(
        "--check", action="store_true",
        help="validate the study whole (options, scenarios, predictors, data, output folder) and run nothing",
    )  # fmt: skip
    b.add_argument(
        "--backend", default="local", help="local (worker processes, default) or ray (tasks on a Ray cluster)"
    )
    b.add_argument("--address", help="Ray cluster address (default: start a local Ray instance)")
    b.add_argument(
        "--ray-connect-timeout", type=_seconds, default=30.0,
        help="seconds to wait for the Ray cluster at --address to answer (default 30)",
    )  # fmt: skip
    b.add_argument(
        "--record", default="none",
        help="rerun recordings in OUT/recordings: none (default), failures (collision, timeout, "
        "fallback), all",
    )  # fmt: skip
    b.add_argument(
        "--video", default="none",
        help="top-down videos in OUT/videos (SCENARIO_PLANNER_sSEED.mp4, contacts marked): none (default), "
        "failures (as --record), all",
    )  # fmt: skip
    b.add_argument("--data", help="ETH/UCY folder for replayed scenes (default: $SIMCROWD_DATA)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.add_argument(
        "--confirm-over", type=_positive("hours"), default=None, metavar="HOURS",
        help="ask for --yes before a batch estimated to take longer than this (default 24 h)",
    )  # fmt: skip
    b.add_argument("--yes", action="store_true", help="run a batch estimated over --confirm-over anyway")
    b.set_defaults(func=cmd_batch)

    bm = sub.add_parser(
        "benchmark",
        help="run planners on the standard benchmark suite beside the shipped baselines and write "
        "the paired report (baseline episodes already in OUT are reused)",
    )
    bm.add_argument(
        "planner", nargs="+",
        help="planners to benchmark: shipped or installed names, or package.module:attr",
    )  # fmt: skip
    bm.add_argument(
        "--suite", default="quick",
        help="quick (default: a minutes-long subset, suite-quick.toml), full (suite.toml), or a study file",
    )  # fmt: skip
    bm.add_argument("--out", help="output folder (default runs/benchmark/SUITE)")
    bm.add_argument("--workers", type=_count(1, 256), default=1, help="worker processes (default 1)")
    bm.add_argument("--timeout", type=_seconds, default=None, help="per-episode wall-clock limit in seconds")
    bm.add_argument("--backend", default="local", help="local (default) or ray")
    bm.add_argument("--address", help="Ray cluster address (default: start a local Ray instance)")
    bm.add_argument("--data", help="ETH/UCY folder for replayed scenes (default: $SIMCROWD_DATA)")
    bm.add_argument("--quiet", action="store_true", help="no progress bar")
    bm.set_defaults(func=cmd_benchmark)

    rd = sub.add_parser("render", help="draw a finished episode again as a top-down video (.mp4 or .gif)")
    rd.add_argument(
        "episode",
        help="a recording (.rrd), its .frames.npz beside it, or a run result (.json), which names its frames",
    )
    rd.add_argument(
        "--video", metavar="OUT.mp4|OUT.gif",
        help="the video to write (default: beside the episode, runs/X.json -> runs/X.mp4)",
    )  # fmt: skip
    rd.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1: real time)")
    rd.set_defaults(func=cmd_render)

    rp = sub.add_parser("report", help="summarise a batch folder: markdown table, CSV/parquet, PNG plots")
    rp.add_argument("outdir", help="a batch output folder (holding results.sqlite)")
    rp.set_defaults(func=cmd_report)

    cr = sub.add_parser("crowd", help="the simulated crowd")
    crsub = cr.add_subparsers(dest="crowd_command", required=True)
    v = crsub.add_parser(
        "validate", help="simulate the held-out ETH/UCY scenes and compare the crowd with the recordings"
    )
    v.add_argument("--data", help="ETH/UCY folder (default: $SIMCROWD_DATA)")
    v.add_argument(
        "--scene", action="append", help="a test scene, repeatable (default: the five folds' test scenes)"
    )
    v.add_argument(
        "--model", action="append", help="reactive, social-pec, orca, cv (repeatable; default all)"
    )
    v.add_argument("--json", action="store_true", help="print JSON instead of a table")
    v.add_argument("--plot", help="write speed and closest-distance histograms (.png)")
    v.add_argument("--threads", type=_count(1, 256), default=1, help="torch threads (default 1)")
    v.add_argument(
        "--robot-seeds",
        type=_count(0, 100),
        default=3,
        help="seeds of the robot walks through the synthetic and window scenes (herding, passing "
        "behind, the synthetic crowds' statistics; default 3, 0 skips them)",
    )
    v.add_argument(
        "--dynamics-seeds",
        type=_count(0, 100),
        default=1,
        help="seeds of the pedestrian-dynamics settings (the speed-density relation in a walled corridor "
        "against Weidmann's, bottleneck flow against laboratory experiments; default 1, 0 skips them)",
    )
    v.add_argument(
        "--density",
        type=float,
        action="append",
        help="corridor density, ped/m^2 (repeatable; default 0.25-3)",
    )
    v.add_argument(
        "--width", type=float, action="append", help="bottleneck width, m (repeatable; default 0.8-2)"
    )
    v.add_argument("--dynamics-plot", help="write speed against density and flow against width (.png)")
    v.add_argument("--quiet", action="store_true", help="no progress bar")
    v.set_defaults(func=cmd_crowd_validate)

    da = sub.add_parser("data", help="the ETH/UCY recordings")
    dasub = da.add_subparsers(dest="data_command", required=True)
    dck = dasub.add_parser(
        "check",
        help="read every file of an ETH/UCY copy and compare each fold's window counts with the "
        "standard copy's (exit 1 if they differ, 2 for a missing or malformed file)",
    )
    dck.add_argument("dir", nargs="?", metavar="DIR", help="the data folder (default: $SIMCROWD_DATA)")
    dck.set_defaults(func=cmd_data_check)

    sc = sub.add_parser("scenarios", help="the shipped scenarios")
    scsub = sc.add_subparsers(dest="scenarios_command", required=True)
    ls = scsub.add_parser("list", help="list shipped scenarios with their tags")
    ls.add_argument("--tag", help="only scenarios with this tag")
    ls.set_defaults(func=cmd_scenarios)
    ck = scsub.add_parser(
        "check",
        help="show that each scenario can be solved: a contact-free way to the goal within the robot's "
        "limits, knowing where the pedestrians will be (exit 2 if any cannot)",
    )
    ck.add_argument(
        "names", nargs="*", metavar="NAME", help="shipped scenario names or .toml files (default: all)"
    )
    ck.add_argument("--data", help="ETH/UCY folder for replayed scenes (default: $SIMCROWD_DATA)")
    ck.add_argument("--json", action="store_true", help="print JSON (with each path) instead of a table")
    ck.set_defaults(func=cmd_scenarios_check)
    return p


def _warn_in_one_line(message: Warning | str, category: type[Warning], *rest: object, **kw: object) -> None:
    """A plugin that failed to load, as one line on stderr (the others still load); other
    warnings as Python shows them."""
    from simcrowd.core.plugins import PluginWarning

    if issubclass(category, PluginWarning):
        print(f"simcrowd: warning: {message}", file=sys.stderr)
    else:
        _show_warning(message, category, *rest, **kw)  # type: ignore[arg-type]


_show_warning = warnings.showwarning


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    warnings.showwarning = _warn_in_one_line
    try:
        return int(args.func(args))
    except SimCrowdError as e:
        print(f"simcrowd: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # a file that cannot be written or read: say which, no traceback
        print(f"simcrowd: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM where a command handles it (Interrupted)
        import signal

        signum = int(getattr(e, "signum", signal.SIGINT))
        print(f"simcrowd: {str(e) or f'interrupted ({signal.Signals(signum).name})'}", file=sys.stderr)
        return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
