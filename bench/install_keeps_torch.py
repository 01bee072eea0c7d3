"""Installing simcrowd into an environment that already has its own torch keeps that torch.

Makes a fresh venv, installs another torch release than the constraints file's (``--torch``, one
that satisfies the package's lower bound), then installs this checkout into it the way a
researcher would, without the constraints file, and checks that the torch there is still the one
installed first, byte for byte in its metadata, and that an episode runs on it.

    python bench/install_keeps_torch.py --torch 2.14.1 --page docs/results/install-keeps-torch.md

Several GB for a CUDA build of torch: minutes, not part of the test suite.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

import docs_page  # noqa: E402

# The version and a digest of the installed files' record: a reinstall of the same version shows too.
PROBE = (
    "import hashlib, importlib.metadata as m, torch; "
    "record = m.distribution('torch').read_text('RECORD'); "
    "print(torch.__version__, hashlib.sha256(record.encode()).hexdigest()[:16])"
)
EPISODE = (
    "import simcrowd; sc = simcrowd.load_scenario('circle-5'); "
    "r = simcrowd.run_episode(sc, simcrowd.episode_planner('go-to-goal', sc), "
    "simcrowd.episode_predictor('social-pec', sc), seed=0); "
    "import torch; print(torch.__version__, r.log.end_reason, r.metrics['success'])"
)


def run(*cmd: str) -> str:
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode:
        sys.exit(f"{' '.join(cmd)} failed:\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    return out.stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--torch", default="2.14.1", help="the torch release the environment holds first")
    ap.add_argument("--page", help="write the result as a docs page")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        venv = Path(tmp) / "venv"
        py = str(venv / "bin" / "python")
        t0 = time.perf_counter()
        run(sys.executable, "-m", "venv", str(venv))
        run(py, "-m", "pip", "install", "-q", f"torch=={args.torch}")
        before = run(py, "-c", PROBE)
        t_torch = time.perf_counter() - t0
        # As a researcher installs it: no constraints file, the package's own requirements only.
        run(py, "-m", "pip", "install", "-q", str(ROOT))
        after = run(py, "-c", PROBE)
        episode = run(py, "-c", EPISODE)
        wall = time.perf_counter() - t0
    kept = before == after
    rows = [
        ("torch installed first", before.split()[0]),
        ("torch after installing simcrowd", after.split()[0]),
        ("torch's installed files unchanged", "yes" if kept else "NO"),
        ("an episode on it (torch, end, success)", episode),
        ("wall time (torch install; all)", f"{t_torch:.0f} s; {wall:.0f} s"),
    ]
    table = "| check | result |\n|---|---|\n" + "\n".join(f"| {a} | {b} |" for a, b in rows)
    print(table)
    if args.page:
        docs_page.write(args.page, "Installing into an environment with its own torch", table + "\n")
    if not kept:
        sys.exit("installing simcrowd changed the environment's torch")


if __name__ == "__main__":
    main()
