"""Episode videos, encoded for real and decoded back; `simcrowd run`'s outcome line, progress bar,
viewer command; `simcrowd render`; a study's failure videos and a resumed batch's running rates."""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError
from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.metrics import episode_outcome
from simcrowd.simulation.record import video_frames
from simcrowd.simulation.scenario import load_scenario
from simcrowd.tooling.batch import EpisodeSpec, load_study, run_batch
from simcrowd.tooling.batch.executors import Progress
from simcrowd.tooling.batch.run import video_names
from simcrowd.tooling.cli import main
from simcrowd.viz.recording import viewer_command
from simcrowd.viz.video import (
    OBSTACLE_COLOR,
    Renderer,
    count_video_frames,
    episode_frames,
    frames_path,
    load_frames,
    save_frames,
    write_video,
)


@pytest.fixture(scope="module")
def episode():
    sc = dataclasses.replace(load_scenario("circle-10"), time_limit_s=3.0)
    return run_episode(sc, episode_planner("stop-and-wait", sc), episode_predictor("cv", sc), seed=1)


def test_mp4_and_gif_are_encoded_for_real_and_decode_to_every_frame(episode, tmp_path: Path) -> None:
    frames = episode_frames(episode.log, fps=10)
    assert frames.n_frames == 31  # 0 to 3 s at 10 frames per second
    for name in ("e.mp4", "e.gif"):
        n = write_video(episode.log, tmp_path / name, fps=10, size_px=200)
        assert n == 31 and count_video_frames(tmp_path / name) == 31
    with open(tmp_path / "e.mp4", "rb") as f:
        assert f.read(12)[4:8] == b"ftyp"  # an MP4 container, not something that merely has the name


def test_a_frame_shows_the_episode(episode) -> None:
    frames = episode_frames(episode.log)
    image = Renderer(frames, size_px=480).draw(20)
    assert image.shape == (480, 480, 3) and image.dtype == np.uint8
    forecast = np.isfinite(frames.forecast_mean[20]).all(axis=(1, 2))
    assert forecast.any() and np.isfinite(frames.plan[20]).all(axis=1).sum() > 1  # its planned path
    robot_blue = (np.abs(image.astype(int) - [40, 112, 255]).sum(-1) < 40).sum()
    assert robot_blue > 30  # the robot disc is drawn


def test_saved_frames_round_trip(episode, tmp_path: Path) -> None:
    frames = episode_frames(episode.log)
    back = load_frames(save_frames(frames, tmp_path / "x.frames.npz"))
    for f in dataclasses.fields(frames):
        a, b = getattr(frames, f.name), getattr(back, f.name)
        nan = isinstance(a, np.ndarray) and a.dtype.kind == "f"  # contact_label holds strings
        assert np.array_equal(a, b, equal_nan=nan) if isinstance(a, np.ndarray) else a == b, f.name
    with pytest.raises(ConfigError, match="no saved frames"):
        load_frames(tmp_path / "missing.frames.npz")


def test_bad_video_paths_are_one_line_errors(episode, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\.mp4 or \.gif"):
        write_video(episode.log, tmp_path / "out.avi")
    with pytest.raises(ConfigError, match="speed"):
        write_video(episode.log, tmp_path / "out.mp4", speed=0.0)


def test_outcome_words() -> None:
    assert episode_outcome({"collision": 0.0, "duration_s": 12.34}, "goal") == "goal reached at 12.3 s"
    said = episode_outcome({"collision": 1.0, "collision_count": 2.0, "duration_s": 9.0}, "goal")
    assert said.startswith("collision (2 contacts), then goal reached") and "no success" in said
    assert episode_outcome({"collision": 0.0, "duration_s": 60.0}, "timeout").startswith("time limit")
    assert episode_outcome({}, "error: boom") == "error: boom"


def test_cli_run_says_how_it_ended_writes_a_video_and_render_redraws_it(tmp_path: Path, capsys) -> None:
    js, rrd, mp4 = tmp_path / "r.json", tmp_path / "r.rrd", tmp_path / "v" / "r.mp4"
    args = [
        "run",
        "circle-5",
        "--planner",
        "go-to-goal",
        "--predictor",
        "cv",
        "--quiet",
        "--json-out",
        str(js),
    ]
    assert main([*args, "--record", str(rrd), "--video", str(mp4)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("ended  ") and out[2] == "outcome"  # how it ended, before the table
    result = json.loads(js.read_text())
    assert out[1] == f"ended  {result['outcome']}" and result["end"] in ("goal", "timeout")
    n = count_video_frames(mp4)
    # One frames file, beside the recording, and the result names it (relative to its own folder).
    assert sorted(p.name for p in tmp_path.rglob("*.frames.npz")) == ["r.frames.npz"]
    assert n == episode_frames_count(result) and js.parent / result["frames"] == frames_path(rrd)
    for src in (js, rrd):  # redrawn from the run's result and from the recording
        gif = tmp_path / f"again_{src.suffix[1:]}.gif"
        assert main(["render", str(src), "--video", str(gif)]) == 0
        assert count_video_frames(gif) == n
    assert main(["render", str(tmp_path / "nothing.rrd"), "--video", str(gif)]) == 2
    assert "no saved frames" in capsys.readouterr().err


def test_a_recorded_run_writes_one_frames_file_that_both_outputs_find(tmp_path: Path) -> None:
    """The recording and the result in different folders: the frames are kept once, beside the
    recording; the result names them, and render finds them from the result as from the recording."""
    rrd, js = tmp_path / "rec" / "a.rrd", tmp_path / "res" / "a.json"
    argv = ["run", "circle-5", "--planner", "go-to-goal", "--predictor", "cv", "--quiet"]
    assert main([*argv, "--record", str(rrd), "--json-out", str(js)]) == 0
    assert list(tmp_path.rglob("*.frames.npz")) == [frames_path(rrd)]
    assert json.loads(js.read_text())["frames"] == os.path.join("..", "rec", "a.frames.npz")
    for src in (js, rrd):
        assert main(["render", str(src), "--video", str(tmp_path / f"{src.suffix[1:]}.gif")]) == 0
    assert count_video_frames(tmp_path / "json.gif") == count_video_frames(tmp_path / "rrd.gif")


def test_render_finds_the_frames_beside_a_result_made_in_another_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The result records its frames relative to the folder the run was made in; render reads them
    from beside the result, wherever it is called from."""
    made, elsewhere = tmp_path / "made", tmp_path / "elsewhere"
    made.mkdir()
    elsewhere.mkdir()
    monkeypatch.chdir(made)
    argv = ["run", "circle-5", "--planner", "go-to-goal", "--predictor", "cv", "--quiet", "--seed", "0"]
    assert main(argv) == 0  # runs/circle-5_go-to-goal_cv_s0.json, frames beside it
    result = made / "runs" / "circle-5_go-to-goal_cv_s0.json"
    assert not Path(json.loads(result.read_text())["frames"]).is_absolute()
    monkeypatch.chdir(elsewhere)
    assert main(["render", str(result), "--video", "again.gif"]) == 0
    assert count_video_frames(elsewhere / "again.gif") == episode_frames_count(json.loads(result.read_text()))
    # No --video: the video lands beside the result, not in the folder render is called from.
    assert main(["render", str(result)]) == 0
    assert count_video_frames(result.with_suffix(".mp4")) == count_video_frames(elsewhere / "again.gif")
    assert sorted(p.name for p in elsewhere.iterdir()) == ["again.gif"]


def episode_frames_count(result: dict) -> int:
    return round(result["metrics"]["duration_s"] * 10) + 1


def test_the_progress_bar_ends_at_100_percent_when_the_goal_comes_early(capsys) -> None:
    sc = load_scenario("circle-5")
    r = run_episode(sc, episode_planner("go-to-goal", sc), episode_predictor("cv", sc), progress=True)
    assert r.log.end_reason == "goal" and r.metrics["duration_s"] < sc.time_limit_s
    last = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()[-1]
    assert "100%" in last and f"{r.metrics['duration_s']:.1f}/{r.metrics['duration_s']:.1f}" in last


def test_the_viewer_command_works_without_an_activated_venv(tmp_path: Path) -> None:
    cmd = shlex.split(viewer_command(tmp_path / "x.rrd"))
    assert cmd[-1] == str(tmp_path / "x.rrd") and Path(cmd[0]).is_absolute()
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp")}  # no venv on PATH
    res = subprocess.run([*cmd[:-1], "--help"], capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0 and "rerun" in res.stdout.lower()


STUDY = """
name = "tiny-video"
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = [0, 1]
time_limit_s = 2.0

[[planners]]
name = "stand-still"
"""


def test_a_study_writes_videos_of_its_failures(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(STUDY)
    study = load_study(tmp_path / "s.toml")
    summary = run_batch(study, tmp_path / "out", progress=False, videos="failures")
    assert summary["done"] == 2
    videos = sorted((tmp_path / "out" / "videos").glob("*.mp4"))
    # Standing still 2 s: both time out, both are failures; named by scenario, planner and seed.
    assert [v.name for v in videos] == ["circle-5_stand-still_s0.mp4", "circle-5_stand-still_s1.mp4"]
    assert all(count_video_frames(v) == 21 for v in videos)


def test_video_names_are_readable_and_unique_within_a_study() -> None:
    eps = [
        EpisodeSpec("circle-5", "mpc", (), "cv", 0),
        EpisodeSpec("circle-5", "mpc", (), "social-pec", 0),  # the predictor tells these two apart
        EpisodeSpec("circle-5", "mpc", (("delta", 0.01),), "cv", 1),  # and options only the key
        EpisodeSpec("circle-5", "mpc", (("delta", 0.05),), "cv", 1),
        EpisodeSpec("scenarios/synthetic/circle-5.toml", "go-to-goal", (), "cv", 0),
    ]
    names = video_names(eps)
    assert [names[ep.key] for ep in eps] == [
        "circle-5_mpc_s0_cv",
        "circle-5_mpc_s0_social-pec",
        f"circle-5_mpc_s1_cv_{eps[2].key[:8]}",
        f"circle-5_mpc_s1_cv_{eps[3].key[:8]}",
        "circle-5_go-to-goal_s0",
    ]


def test_a_failure_video_marks_the_contact_and_says_how_it_ended(tmp_path: Path) -> None:
    sc = load_scenario("circle-5")  # go-to-goal touches pedestrian 0 at 6.0 s, then reaches its goal
    r = run_episode(sc, episode_planner("go-to-goal", sc), episode_predictor("cv", sc), seed=0)
    assert r.metrics["collision_count"] == 1
    frames = video_frames(r.log, r.metrics)
    assert len(frames.contact_time_s) == 1 and frames.contact_label[0].endswith("pedestrian 0")
    assert frames.outcome == episode_outcome(r.metrics, r.log.end_reason)
    assert frames.outcome.startswith("collision (1 contact)")
    # Marked where the robot's surface met the pedestrian at the onset.
    k = int(np.searchsorted(r.log.time_s, r.log.time_s[0] + frames.contact_time_s[0]))
    gap = np.hypot(*(frames.contact_xy[0] - r.log.robot_pose[k, :2]))
    assert abs(gap - r.log.robot_radius_m) < 0.1
    save_frames(frames, tmp_path / "f.frames.npz")
    again = load_frames(tmp_path / "f.frames.npz")
    assert again.outcome == frames.outcome and list(again.contact_label) == list(frames.contact_label)
    np.testing.assert_array_equal(again.contact_xy, frames.contact_xy)
    # The frame after the onset has red where the same frame without the marks has none.
    i = int(np.searchsorted(frames.time_s, frames.contact_time_s[0])) + 2
    plain = dataclasses.replace(frames, contact_time_s=np.zeros(0), contact_xy=np.zeros((0, 2)),
                                contact_label=np.zeros(0, dtype=str), outcome="")  # fmt: skip

    def red(img: np.ndarray) -> int:
        return int(((img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)).sum())

    assert red(Renderer(frames, size_px=256).draw(i)) > 50 and red(Renderer(plain, size_px=256).draw(i)) == 0
    # Frames saved before contacts were kept still load, with none.
    old = {f.name: np.asarray(getattr(frames, f.name)) for f in dataclasses.fields(frames)}
    for key in ("contact_time_s", "contact_xy", "contact_label", "outcome"):
        del old[key]
    np.savez_compressed(tmp_path / "old.frames.npz", **old)  # type: ignore[arg-type]  # numpy stub
    assert load_frames(tmp_path / "old.frames.npz").outcome == ""


def test_a_resumed_batch_counts_the_stored_episodes_in_its_rates() -> None:
    bar = Progress(total=4, initial=3, enabled=False)
    bar.stored(
        [
            {"success": 1.0, "collision": 0.0},
            {"success": 1.0, "collision": 0.0},
            {"success": 0.0, "collision": 1.0},
        ]
    )
    bar.add("done", {"metrics": {"success": 1.0, "collision": 0.0}})
    assert (bar.n, bar.success, bar.collision) == (4, 3, 1)  # 75 % success over all four, not 100 %


def test_the_final_progress_line_is_drawn_once(capsys) -> None:
    """Every redraw lands in a log (CI, a file, a pipe) as a line of its own: the bar draws each
    episode once (not once for the rates and again for the count), and the last line once."""
    bar = Progress(total=3, initial=0, enabled=True)
    bar.bar.mininterval = bar.bar.miniters = 0  # draw every update, however fast they come
    for _ in range(3):
        bar.add("done", {"metrics": {"success": 1.0, "collision": 0.0}})
    bar.close()
    lines = [ln.strip() for ln in capsys.readouterr().err.replace("\r", "\n").splitlines() if ln.strip()]
    assert sum("3/3" in ln for ln in lines) == 1 and "success=100%" in lines[-1]
    assert [ln.split("|")[2].split()[0] for ln in lines] == ["0/3", "1/3", "2/3", "3/3"]


def test_a_frame_fills_the_walls_in_their_colour(tmp_path: Path) -> None:
    sc = dataclasses.replace(load_scenario("doorway-low"), time_limit_s=1.0)
    r = run_episode(sc, episode_planner("go-to-goal", sc), episode_predictor("cv", sc), seed=0)
    frames = episode_frames(r.log)
    assert frames.obstacles.shape[0] == sc.obstacle_map.n_pieces
    back = load_frames(save_frames(frames, tmp_path / "walls.frames.npz"))
    np.testing.assert_array_equal(back.obstacles, frames.obstacles)
    wall_colour = np.array([int(OBSTACLE_COLOR[i : i + 2], 16) for i in (1, 3, 5)])

    def colour_at(renderer: Renderer, xy: tuple[float, float]) -> np.ndarray:
        image = renderer.draw(0)
        x, y = renderer.ax.transData.transform(xy)
        return image[image.shape[0] - 1 - round(y), round(x)].astype(int)

    walls = Renderer(back, size_px=400)
    # Inside the dividing wall's upper half, on the floor of a room, and the same point undrawn.
    assert np.abs(colour_at(walls, (0.0, 2.2)) - wall_colour).sum() < 30
    assert np.abs(colour_at(walls, (-3.0, 2.2)) - wall_colour).sum() > 100
    bare = Renderer(dataclasses.replace(back, obstacles=np.zeros((0, 0, 2))), size_px=400)
    assert np.abs(colour_at(bare, (0.0, 2.2)) - wall_colour).sum() > 100
