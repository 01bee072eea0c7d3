"""ETH/UCY scene files and the Social-GAN / Social-STGCNN leave-one-out windows.

Each file is read whole and validated (errors name the file and line). Time is indexed by the sorted
unique frames of a file; a window is ``seq_len`` consecutive indices, sliding by one, keeping only the
pedestrians present in all of its frames, and only windows with at least ``min_peds`` of them.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simcrowd.core.errors import ConfigError, DataError, UnknownNameError
from simcrowd.core.tables import MAX_COORD_M
from simcrowd.core.timebase import DT_S, OBS_LEN, PRED_LEN  # also importable from here, with the data

# The real time between two frames where it is not DT_S (see at_real_speed).
REAL_FRAME_S: dict[str, float] = {"biwi_eth": DT_S * 10 / 6}

# Fold name -> the scene files that are its test set.
FOLD_SCENES: dict[str, tuple[str, ...]] = {
    "eth": ("biwi_eth",),
    "hotel": ("biwi_hotel",),
    "univ": ("students001", "students003"),
    "zara1": ("crowds_zara01",),
    "zara2": ("crowds_zara02",),
}
FOLDS = tuple(FOLD_SCENES)
# Scenes used for training only, in every fold.
EXTRA_SCENES = ("crowds_zara03", "uni_examples")
ALL_SCENES = tuple(s for f in FOLDS for s in FOLD_SCENES[f]) + EXTRA_SCENES
SPLITS = ("train", "val", "test")


def held_out_fold(scene: str | None) -> str | None:
    """The leave-one-out fold whose test set holds ``scene`` (its weights never saw it); None for
    synthetic crowds and the scenes every fold trains on."""
    for fold, scenes in FOLD_SCENES.items():
        if scene in scenes:
            return fold
    return None


def resolve_data_dir(path: str | os.PathLike[str] | None = None) -> Path:
    """The ETH/UCY folder: ``path`` if given, else ``$SIMCROWD_DATA``."""
    if path is None:
        path = os.environ.get("SIMCROWD_DATA")
        if not path:
            raise ConfigError("no data folder: pass --data DIR or set SIMCROWD_DATA")
    p = Path(path)
    if not p.is_dir():
        raise DataError(f"{p}: data folder not found (expected all_data/, train/, val/ inside)")
    return p


def check_fold(fold: str) -> str:
    if fold not in FOLD_SCENES:
        raise UnknownNameError("fold", fold, FOLDS)
    return fold


def read_scene_file(path: str | os.PathLike[str]) -> np.ndarray:
    """Rows ``(frame, ped_id, x_m, y_m)`` of one file, shape (R, 4) float64, validated."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: scene file not found")
    rows: list[list[float]] = []
    seen: dict[tuple[float, float], int] = {}
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise DataError(
            f"{path}: not UTF-8 text (byte {e.start}); expected rows of frame, ped_id, x, y"
        ) from None
    with io.StringIO(text) as f:
        for lineno, line in enumerate(f, 1):
            if not line.strip():
                continue
            fields = line.split()
            if len(fields) != 4:
                raise DataError(
                    f"{path}:{lineno}: expected 4 columns (frame, ped_id, x, y), found {len(fields)}"
                )
            try:
                vals = [float(v) for v in fields]
            except ValueError:
                raise DataError(
                    f"{path}:{lineno}: non-numeric value in {line.strip()!r} "
                    "(expected numbers: frame, ped_id, x, y)"
                ) from None
            if not all(math.isfinite(v) for v in vals):
                raise DataError(f"{path}:{lineno}: NaN or infinite value in {line.strip()!r}")
            if max(abs(vals[2]), abs(vals[3])) > MAX_COORD_M:  # as a scenario's points: a typo, not a scene
                raise DataError(
                    f"{path}:{lineno}: expected positions within +-{MAX_COORD_M:g} m, found {line.strip()!r}"
                )
            if not (vals[1].is_integer() and abs(vals[1]) < 2**53):  # ids are compared as integers
                raise DataError(
                    f"{path}:{lineno}: expected a whole-number pedestrian id below 2^53, found {fields[1]}"
                )
            key = (vals[0], vals[1])
            if key in seen:
                raise DataError(
                    f"{path}:{lineno}: duplicate row for frame {vals[0]:g}, pedestrian {vals[1]:g} "
                    f"(first at line {seen[key]})"
                )
            seen[key] = lineno
            rows.append(vals)
    if not rows:
        raise DataError(f"{path}: empty file (expected rows of frame, ped_id, x, y)")
    return np.asarray(rows, dtype=np.float64)


@dataclass(frozen=True)
class Scene:
    """One file as a dense grid: ``pos (F, P, 2)`` metres, ``present (F, P)``, over sorted frames."""

    name: str
    frames: np.ndarray  # (F,) frame numbers
    ped_ids: np.ndarray  # (P,)
    pos: np.ndarray  # (F, P, 2), NaN where absent
    present: np.ndarray  # (F, P) bool


def scene_from_rows(name: str, rows: np.ndarray) -> Scene:
    frames, f_idx = np.unique(rows[:, 0], return_inverse=True)
    ped_ids, p_idx = np.unique(rows[:, 1], return_inverse=True)
    pos = np.full((len(frames), len(ped_ids), 2), np.nan)
    present = np.zeros((len(frames), len(ped_ids)), dtype=bool)
    pos[f_idx, p_idx] = rows[:, 2:4]
    present[f_idx, p_idx] = True
    return Scene(name, frames, ped_ids, pos, present)


def load_scene(path: str | os.PathLike[str]) -> Scene:
    path = Path(path)
    return scene_from_rows(path.stem, read_scene_file(path))


def at_real_speed(scene: Scene) -> Scene:
    """``scene`` on a grid 0.4 s apart in real time, for simulation.

    The prediction benchmark indexes every file 0.4 s per frame and must keep doing so, but
    biwi_eth was interpolated from annotations 6 video frames apart onto a 10-frame grid
    (Social-GAN issue 84, Trajectron++ issue 67): its frames are ``REAL_FRAME_S`` apart, and
    replayed at 0.4 s its people walk at a median 2.5 m/s. Real time follows the frame numbers, so
    a run of dropped frames stays as long as it was. Positions are interpolated linearly between
    the frames on either side where both hold the pedestrian. Other scenes are returned as they are.
    """
    step = REAL_FRAME_S.get(scene.name)
    if step is None or len(scene.frames) < 2:
        return scene
    frame_step = float(np.median(np.diff(scene.frames)))
    t = (scene.frames - scene.frames[0]) / frame_step * step  # (F,) real seconds
    new_t = np.arange(0.0, t[-1] + 1e-9, DT_S)
    hi = np.clip(np.searchsorted(t, new_t, side="right"), 1, len(t) - 1)
    lo = hi - 1
    f = np.clip((new_t - t[lo]) / (t[hi] - t[lo]), 0.0, 1.0)[:, None]
    on = f[:, 0] < 1e-9
    present = scene.present[lo] & (scene.present[hi] | on[:, None])
    pos = (1 - f[..., None]) * scene.pos[lo] + f[..., None] * scene.pos[hi]
    pos = np.where(on[:, None, None], scene.pos[lo], pos)
    pos = np.where(present[..., None], pos, np.nan)
    frames = scene.frames[0] + frame_step * np.arange(len(new_t))
    return Scene(scene.name, frames, scene.ped_ids, pos, present)


@dataclass(frozen=True)
class Windows:
    """Pedestrian windows of one split, flattened: window ``w`` holds ``traj[offsets[w]:offsets[w+1]]``.

    ``traj (S, T, 2)`` float32 metres, S pedestrian-windows over all windows.
    """

    traj: np.ndarray
    offsets: np.ndarray  # (W + 1,)
    scene: tuple[str, ...]  # (W,) scene name of each window
    start_frame: np.ndarray  # (W,) first frame number of each window

    @property
    def n_windows(self) -> int:
        return len(self.offsets) - 1

    @property
    def n_peds(self) -> int:
        return int(self.offsets[-1])

    def window(self, w: int) -> np.ndarray:
        """Trajectories ``(M, T, 2)`` of window ``w``."""
        return self.traj[self.offsets[w] : self.offsets[w + 1]]

    def window_index(self) -> np.ndarray:
        """Window of each pedestrian-window, shape (S,)."""
        return np.repeat(np.arange(self.n_windows), np.diff(self.offsets))


def subset_windows(w: Windows, n: int) -> Windows:
    """``n`` windows evenly spread over ``w`` (all of them when it has fewer)."""
    keep = np.unique(np.linspace(0, w.n_windows - 1, min(n, w.n_windows)).round().astype(int))
    parts = [w.window(i) for i in keep]
    counts = np.array([len(p) for p in parts])
    return Windows(
        np.concatenate(parts),
        np.r_[0, np.cumsum(counts)],
        tuple(w.scene[i] for i in keep),
        w.start_frame[keep],
    )


def scene_windows(scene: Scene, *, seq_len: int) -> list[np.ndarray]:
    """Windows of one scene as ``(M, seq_len, 2)`` arrays, in time order, with their start index."""
    n_frames = len(scene.frames)
    if n_frames < seq_len:
        return []
    csum = np.concatenate([np.zeros((1, scene.present.shape[1]), int), np.cumsum(scene.present, 0)])
    full = (csum[seq_len:] - csum[:-seq_len]) == seq_len  # (F - seq_len + 1, P)
    return [scene.pos[s : s + seq_len, full[s]].transpose(1, 0, 2) for s in range(len(full))]


def windows_from_scenes(scenes: list[Scene], *, seq_len: int, min_peds: int) -> Windows:
    trajs: list[np.ndarray] = []
    names: list[str] = []
    starts: list[float] = []
    for sc in scenes:
        for s, win in enumerate(scene_windows(sc, seq_len=seq_len)):
            if len(win) >= min_peds:
                trajs.append(win)
                names.append(sc.name)
                starts.append(sc.frames[s])
    counts = np.array([len(t) for t in trajs], dtype=np.int64)
    traj = np.concatenate(trajs).astype(np.float32) if trajs else np.zeros((0, seq_len, 2), np.float32)
    return Windows(traj, np.concatenate([[0], np.cumsum(counts)]), tuple(names), np.asarray(starts))


def split_files(data_dir: Path, fold: str, split: str) -> list[Path]:
    """The files of ``split`` for leave-one-out ``fold`` (``fold='all'``: every scene)."""
    if split not in SPLITS:
        raise UnknownNameError("split", split, SPLITS)
    if fold == "all":
        held_out: tuple[str, ...] = ()
        if split == "test":
            raise ConfigError("fold 'all' trains on every scene and has no test split")
    else:
        held_out = FOLD_SCENES[check_fold(fold)]
    if split == "test":
        return [data_dir / "all_data" / f"{s}.txt" for s in held_out]
    return [data_dir / split / f"{s}_{split}.txt" for s in ALL_SCENES if s not in held_out]


def load_split(
    data_dir: str | os.PathLike[str] | None,
    fold: str,
    split: str,
    *,
    seq_len: int = OBS_LEN + PRED_LEN,
    min_peds: int = 2,
) -> Windows:
    """Windows of one fold's split, e.g. ``load_split(dir, 'eth', 'test')``; DataError (one line)
    when its files hold none (nothing to train, select or score on)."""
    root = resolve_data_dir(data_dir)
    files = split_files(root, fold, split)
    w = windows_from_scenes([load_scene(p) for p in files], seq_len=seq_len, min_peds=min_peds)
    if w.n_windows == 0:
        names = ", ".join(str(p) for p in files)
        raise DataError(
            f"{names}: no {seq_len}-frame window with {min_peds} or more pedestrians "
            f"(fold {fold!r}, {split} split)"
        )
    return w


# (windows, pedestrian-windows) of every fold's split in the standard copy, 20-frame windows with 2 or
# more pedestrians: train and test as the Social-GAN / Social-STGCNN loader counts them, val as this
# loader cuts the same copy.
REFERENCE_COUNTS: dict[str, dict[str, tuple[int, int]]] = {
    "eth": {"train": (2785, 29809), "val": (660, 5349), "test": (70, 181)},
    "hotel": {"train": (2594, 29152), "val": (621, 5136), "test": (301, 1053)},
    "univ": {"train": (2076, 9231), "val": (530, 2708), "test": (947, 24334)},
    "zara1": {"train": (2322, 28010), "val": (605, 5118), "test": (602, 2253)},
    "zara2": {"train": (2112, 25507), "val": (501, 4173), "test": (921, 5833)},
}


def scene_files(data_dir: Path) -> list[Path]:
    """Every file the layout holds: ``all_data/SCENE.txt``, ``train/SCENE_train.txt``,
    ``val/SCENE_val.txt`` for each of ``ALL_SCENES``."""
    return [data_dir / "all_data" / f"{s}.txt" for s in ALL_SCENES] + [
        data_dir / split / f"{s}_{split}.txt" for split in ("train", "val") for s in ALL_SCENES
    ]


@dataclass(frozen=True)
class SplitCount:
    """One fold's split in a checked copy, beside the standard copy's counts."""

    fold: str
    split: str
    n_windows: int
    n_peds: int
    expected: tuple[int, int]  # (windows, pedestrian-windows) of the standard copy

    @property
    def ok(self) -> bool:
        return (self.n_windows, self.n_peds) == self.expected


def check_data(data_dir: str | os.PathLike[str] | None) -> list[SplitCount]:
    """Read every file of an ETH/UCY copy and count each fold's windows, for
    ``simcrowd data check``: a missing file or a malformed line is a DataError naming it (one line);
    counts that differ from ``REFERENCE_COUNTS`` are returned, not raised (a copy cut otherwise may
    still be what its owner wants)."""
    root = resolve_data_dir(data_dir)
    files = scene_files(root)
    missing = [p for p in files if not p.is_file()]
    if missing:
        raise DataError(
            f"{missing[0]}: scene file not found (expected all_data/SCENE.txt, train/SCENE_train.txt "
            f"and val/SCENE_val.txt for {len(ALL_SCENES)} scenes; {len(missing)} of {len(files)} missing)"
        )
    scenes = {p: load_scene(p) for p in files}  # each file read once, for every fold that uses it
    counts = []
    for fold in FOLDS:
        for split in SPLITS:
            w = windows_from_scenes(
                [scenes[p] for p in split_files(root, fold, split)], seq_len=OBS_LEN + PRED_LEN, min_peds=2
            )
            counts.append(SplitCount(fold, split, w.n_windows, w.n_peds, REFERENCE_COUNTS[fold][split]))
    return counts
