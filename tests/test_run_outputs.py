"""`simcrowd run`'s outputs when they cannot all be written: paths that coincide, a video path that
cannot be written, a recording larger than the disk allows (RLIMIT_FSIZE, as a full disk)."""

from __future__ import annotations

import json
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from simcrowd.tooling.cli import main

REPO = Path(__file__).resolve().parents[1]
RUN = ["run", "circle-5", "--planner", "go-to-goal", "--predictor", "cv", "--quiet"]


@pytest.mark.parametrize(
    ("outputs", "message"),
    [
        (
            ["--record", "same.rrd", "--json-out", "same.rrd"],
            "--json-out same.rrd: the same file as --record",
        ),
        (["--video", "v.gif", "--json-out", "v.gif"], "--video v.gif: the same file as --json-out"),
        (["--record", "x.rrd", "--json-out", "x.frames.npz"], "the frames file kept beside --record x.rrd"),
    ],
)
def test_outputs_that_coincide_are_refused_before_the_episode(
    outputs: list[str],
    message: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main([*RUN, *outputs]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert list(tmp_path.iterdir()) == []  # no episode ran: nothing written


def test_an_unwritable_video_path_is_refused_before_the_episode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main([*RUN, "--video", "/proc/x.mp4"]) == 2
    assert capsys.readouterr().err.strip() == (
        "simcrowd: error: /proc/x.mp4: cannot write the video (No such file or directory)"
    )
    assert not (tmp_path / "runs").exists() or list((tmp_path / "runs").iterdir()) == []


def _fsize(limit_bytes: int) -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))


def test_a_recording_that_cannot_be_written_keeps_the_metrics(tmp_path: Path) -> None:
    """The recording (~200 KB) is larger than a file may grow: the metrics are printed and their
    JSON written, no truncated .rrd is left, no "open with" line advertises one; exit 1."""
    r = subprocess.run(
        [sys.executable, "-m", "simcrowd.tooling.cli", *RUN, "--record", "ep.rrd", "--json-out", "ep.json"],
        cwd=tmp_path, capture_output=True, text=True, timeout=180, preexec_fn=lambda: _fsize(120_000),
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip() == (
        "simcrowd: error: ep.rrd: cannot write the recording (File too large); no partial file was kept"
    )
    assert "success" in r.stdout and "open with" not in r.stdout
    saved = json.loads((tmp_path / "ep.json").read_text())
    assert "cannot write the recording" in saved["recording_error"]
    # The metrics kept are the episode's own: those of the same run with nothing to record.
    r = subprocess.run([sys.executable, "-m", "simcrowd.tooling.cli", *RUN, "--json-out", "whole.json"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=180)  # fmt: skip
    assert r.returncode == 0, r.stderr
    whole = json.loads((tmp_path / "whole.json").read_text())["metrics"]
    for key in ("success", "collision", "min_distance_m", "path_length_m", "time_to_goal_s"):
        assert json.dumps(saved["metrics"][key]) == json.dumps(whole[key]), key  # NaN equal too
    assert not (tmp_path / "ep.rrd").exists() and not list(tmp_path.glob("*.partial*"))
