import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import os
from pathlib import Path

import numpy as np
import pytest

from simcrowd.prediction.data import ALL_SCENES

REPO = Path(__file__).resolve().parents[1]
TEST_DATA = Path(__file__).resolve().parent / "data"


def shared_toml(name: str) -> str:
    """tests/data/NAME: a scenario or study that several test files write, kept in one place."""
    return (TEST_DATA / name).read_text()


def real_data_dir() -> Path | None:
    env = os.environ.get("SIMCROWD_DATA")
    p = Path(env) if env else REPO.parent / "shared" / "data" / "eth_ucy"
    return p if p.is_dir() else None


@pytest.fixture(scope="session")
def real_data() -> Path:
    """The real ETH/UCY folder; in CI its absence is a failure, elsewhere a skip."""
    p = real_data_dir()
    if p is None:
        if os.environ.get("CI"):
            pytest.fail(
                "ETH/UCY data not found: set SIMCROWD_DATA or lay ../shared/data/eth_ucy beside the repo"
            )
        pytest.skip("ETH/UCY data not found (set SIMCROWD_DATA)")
    return p


def write_scene(path: Path, rows: list[tuple[float, float, float, float]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{f:.1f}\t{i:.1f}\t{x:.4f}\t{y:.4f}\n" for f, i, x, y in rows))


def synthetic_rows(
    rng: np.random.Generator, n_peds: int, n_frames: int
) -> list[tuple[float, float, float, float]]:
    """Pedestrians walking straight with a little noise, entering at staggered frames."""
    rows = []
    for p in range(n_peds):
        start = int(rng.integers(0, max(n_frames // 3, 1)))
        pos = rng.uniform(-5, 5, 2)
        vel = rng.normal(0, 1, 2)
        vel = 0.5 * vel / np.linalg.norm(vel)  # 1.25 m/s at 0.4 s steps
        for f in range(start, n_frames):
            pos = pos + vel + rng.normal(0, 0.02, 2)
            rows.append((10.0 * f, float(p + 1), float(pos[0]), float(pos[1])))
    rows.sort()
    return rows


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data folder with the real layout and small synthetic scenes."""
    root = tmp_path_factory.mktemp("eth_ucy")
    rng = np.random.default_rng(0)
    for scene in ALL_SCENES:
        write_scene(root / "all_data" / f"{scene}.txt", synthetic_rows(rng, 6, 40))
        write_scene(root / "train" / f"{scene}_train.txt", synthetic_rows(rng, 5, 30))
        write_scene(root / "val" / f"{scene}_val.txt", synthetic_rows(rng, 4, 25))
    return root
