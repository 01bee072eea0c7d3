from pathlib import Path

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError, DataError, UnknownNameError
from simcrowd.prediction.data import (
    DT_S,
    FOLDS,
    REAL_FRAME_S,
    at_real_speed,
    load_split,
    read_scene_file,
    resolve_data_dir,
    scene_from_rows,
    windows_from_scenes,
)

# Test-split and train-split (windows, pedestrian-windows) of the Social-GAN / Social-STGCNN loader.
TEST_COUNTS = {
    "eth": (70, 181),
    "hotel": (301, 1053),
    "univ": (947, 24334),
    "zara1": (602, 2253),
    "zara2": (921, 5833),
}
TRAIN_COUNTS = {
    "eth": (2785, 29809),
    "hotel": (2594, 29152),
    "univ": (2076, 9231),
    "zara1": (2322, 28010),
    "zara2": (2112, 25507),
}


@pytest.mark.parametrize("fold", FOLDS)
def test_real_split_counts_match_the_protocol(real_data: Path, fold: str) -> None:
    test = load_split(real_data, fold, "test")
    train = load_split(real_data, fold, "train")
    assert (test.n_windows, test.n_peds) == TEST_COUNTS[fold]
    assert (train.n_windows, train.n_peds) == TRAIN_COUNTS[fold]
    assert test.traj.shape[1:] == (20, 2) and np.isfinite(test.traj).all()


def rows_of(frames_peds: dict[int, list[int]]) -> np.ndarray:
    return np.array([(f, p, float(f), float(p)) for f, ps in frames_peds.items() for p in ps], float)


def test_windows_keep_only_pedestrians_present_throughout() -> None:
    # Ped 1 in frames 0..4, ped 2 in 0..4 but missing frame 2, ped 3 in 1..4.
    rows = rows_of({0: [1, 2], 1: [1, 2, 3], 2: [1, 3], 3: [1, 2, 3], 4: [1, 2, 3]})
    w = windows_from_scenes([scene_from_rows("s", rows)], seq_len=3, min_peds=1)
    # Windows start at frames 0, 1, 2: {1}, {1, 3}, {1, 3}.
    assert list(np.diff(w.offsets)) == [1, 2, 2]
    w2 = windows_from_scenes([scene_from_rows("s", rows)], seq_len=3, min_peds=2)
    assert w2.n_windows == 2 and list(w2.start_frame) == [1, 2]
    # Positions follow the sorted frames: x holds the frame number.
    np.testing.assert_array_equal(w2.window(0)[:, :, 0], [[1, 2, 3], [1, 2, 3]])


def test_time_is_indexed_by_unique_frames_not_frame_numbers() -> None:
    rows = rows_of({0: [1, 2], 10: [1, 2], 50: [1, 2]})  # a gap between 10 and 50
    w = windows_from_scenes([scene_from_rows("s", rows)], seq_len=3, min_peds=2)
    assert w.n_windows == 1
    np.testing.assert_array_equal(w.window(0)[0, :, 0], [0, 10, 50])


@pytest.mark.parametrize(
    ("text", "message", "line"),
    [
        ("1\t1\t2.0\n", "expected 4 columns", 2),
        ("1\t1\t2.0\tabc\n", "non-numeric", 2),
        ("1\t1\t2.0\tnan\n", "NaN or infinite", 2),
        ("1\t1\t2.0\tinf\n", "NaN or infinite", 2),
        ("1\t1\t2.0\t1e300\n", "expected positions within +-10000 m", 2),
        (
            "1\t1.5\t2.0\t3.0\n",
            "expected a whole-number pedestrian id below 2^53, found 1.5",
            2,
        ),  # it would merge with 1
        ("1\t1e19\t2.0\t3.0\n", "pedestrian id below 2^53, found 1e19", 2),
        ("1\t1\t2.0\t3.0\n1\t1\t2.5\t3.0\n", "duplicate row for frame 1, pedestrian 1 (first at line 2)", 3),
        ("", "empty file", 0),
    ],
)
def test_malformed_files_name_file_and_line(tmp_path: Path, text: str, message: str, line: int) -> None:
    path = tmp_path / "scene.txt"
    path.write_text("0\t1\t0.0\t0.0\n" + text if text else "")
    with pytest.raises(DataError) as e:
        read_scene_file(path)
    assert message in str(e.value)
    assert str(path) in str(e.value)
    if line:
        assert f"{path}:{line}:" in str(e.value)


def test_missing_data_and_names(tmp_path: Path, tiny_data: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("SIMCROWD_DATA", raising=False)
    with pytest.raises(ConfigError, match="--data"):
        resolve_data_dir(None)
    with pytest.raises(DataError, match="data folder not found"):
        resolve_data_dir(tmp_path / "nope")
    with pytest.raises(UnknownNameError, match="did you mean 'hotel'"):
        load_split(tiny_data, "hotle", "test")
    (tmp_path / "train").mkdir()
    with pytest.raises(DataError, match=r"biwi_hotel_train\.txt: scene file not found"):
        load_split(tmp_path, "eth", "train")


def test_fold_files_leave_the_test_scenes_out(tiny_data: Path) -> None:
    from simcrowd.prediction.data import split_files

    train = {p.name for p in split_files(tiny_data, "univ", "train")}
    assert "students001_train.txt" not in train and "students003_train.txt" not in train
    assert {"crowds_zara03_train.txt", "uni_examples_train.txt"} <= train
    assert [p.name for p in split_files(tiny_data, "univ", "test")] == ["students001.txt", "students003.txt"]


def test_eth_replays_at_real_walking_speed_and_the_others_as_they_are() -> None:
    """biwi_eth's frames are 0.667 s apart in real time: a walker covering 1 m per frame walks at
    1.5 m/s on the simulation's 0.4 s grid; a run of dropped frames keeps its real length."""
    frames = np.r_[np.arange(0, 200, 10), np.arange(260, 400, 10)]  # 5 frames dropped after 190
    rows = np.array([(f, 1.0, f / 10, 0.0) for f in frames])
    eth = at_real_speed(scene_from_rows("biwi_eth", rows))
    v = np.linalg.norm(np.diff(eth.pos[:, 0], axis=0), axis=-1) / DT_S
    np.testing.assert_allclose(v, 1.5, rtol=1e-9)
    assert len(eth.frames) == round(39 * REAL_FRAME_S["biwi_eth"] / DT_S) + 1
    zara = scene_from_rows("crowds_zara01", rows)
    assert at_real_speed(zara) is zara


def test_a_split_without_a_window_is_refused_in_one_line(
    tiny_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A held-out scene too short for one 20-frame window: nothing to score, said before the work."""
    import shutil

    from simcrowd.tooling.cli import main

    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)
    hotel = data / "all_data" / "biwi_hotel.txt"
    hotel.write_text("\n".join(hotel.read_text().splitlines()[:2]) + "\n")
    with pytest.raises(DataError, match=r"biwi_hotel.txt: no 20-frame window with 2 or more pedestrians"):
        load_split(data, "hotel", "test")
    assert (
        main(["predict", "evaluate", "--data", str(data), "--fold", "hotel", "--predictor", "cv", "--quiet"])
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "no 20-frame window" in err and "\n" not in err and "Traceback" not in err


def _data_check(capsys: pytest.CaptureFixture[str], data: Path) -> tuple[int, list[str], str]:
    from simcrowd.tooling.cli import main

    code = main(["data", "check", str(data)])
    out, err = capsys.readouterr()
    return code, out.splitlines(), err.strip()


def test_data_check_passes_the_real_copy_with_the_protocols_counts(
    real_data: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, lines, err = _data_check(capsys, real_data)
    assert (code, err) == (0, "")
    rows = {(f, s): (int(w), int(p), rest) for f, s, w, p, *rest in (ln.split() for ln in lines[2:17])}
    for fold in FOLDS:
        assert rows[fold, "test"] == (*TEST_COUNTS[fold], ["OK"])
        assert rows[fold, "train"] == (*TRAIN_COUNTS[fold], ["OK"])
        assert rows[fold, "val"][2] == ["OK"] and rows[fold, "val"][0] > 0
    assert lines[0] == f"{real_data}: all 24 scene files read"
    assert lines[-1] == "OK: all 15 splits hold the standard copy's windows"


def test_data_check_names_the_splits_a_trimmed_copy_changes(
    real_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Half of Hotel's training file gone: every fold that trains on it differs, hotel's own does not."""
    import shutil

    data = tmp_path / "eth_ucy"
    shutil.copytree(real_data, data)
    hotel = data / "train" / "biwi_hotel_train.txt"
    lines = hotel.read_text().splitlines()
    hotel.chmod(0o644)
    hotel.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    code, out, err = _data_check(capsys, data)
    assert (code, err) == (1, "")
    bad = {tuple(ln.split()[:2]) for ln in out[2:17] if not ln.endswith("OK")}
    assert bad == {(f, "train") for f in FOLDS if f != "hotel"}
    eth_train = next(ln for ln in out if ln.startswith("eth    train"))
    assert eth_train.endswith("expected 2785 / 29809")
    assert out[-1].startswith("4 of 15 splits differ from the standard copy's counts")


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (
            lambda d: (d / "val" / "crowds_zara02_val.txt").unlink(),
            r"val/crowds_zara02_val\.txt: scene file not found \(expected all_data/SCENE\.txt, "
            r"train/SCENE_train\.txt and val/SCENE_val\.txt for 8 scenes; 1 of 24 missing\)",
        ),
        (
            lambda d: (d / "all_data" / "students003.txt").write_text("0\t1\t0.0\t0.0\n10\t1\t0.4\n"),
            r"all_data/students003\.txt:2: expected 4 columns \(frame, ped_id, x, y\), found 3",
        ),
        (
            lambda d: (d / "train" / "uni_examples_train.txt").write_text("0\t1\t0.0\tx\n"),
            r"uni_examples_train\.txt:1: non-numeric value in .* \(expected numbers: frame, ped_id, x, y\)",
        ),
    ],
    ids=["missing-file", "short-line", "non-numeric"],
)
def test_data_check_refuses_a_broken_copy_in_one_line(
    tiny_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: object, message: str
) -> None:
    import re
    import shutil

    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)
    damage(data)  # type: ignore[operator]
    code, out, err = _data_check(capsys, data)
    assert code == 2 and out == []
    assert err.startswith(f"simcrowd: error: {data}/") and "\n" not in err
    assert re.search(message, err), err
