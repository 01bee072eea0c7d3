"""The AVX2 kernel pins of simcrowd/core/kernels.py, each case in a fresh interpreter (numpy chooses its
kernels once, when it loads)."""

import json
import os
import subprocess
import sys

from simcrowd.core.kernels import PIN_VARIABLES

# float64 functions whose AVX-512 and AVX2 kernels round differently, on inputs a closed loop sees.
PROBE = """
import hashlib, json, os
{first}
import numpy as np
from simcrowd.core.kernels import float_kernels
x = np.random.default_rng(0).uniform(-10.0, 10.0, 100_000)
y = np.concatenate([np.exp(x), np.log(np.abs(x) + 0.1), np.arctan2(x, x[::-1]), np.power(np.abs(x), 1.3)])
print(json.dumps({{"digest": hashlib.sha256(y.tobytes()).hexdigest(), "kernels": float_kernels(),
                  "env": {{k: os.environ.get(k) for k in {pins!r}}}}}))
"""


def probe(first: str, **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in PIN_VARIABLES}
    code = PROBE.format(first=first, pins=PIN_VARIABLES)
    out = subprocess.run([sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_import_simcrowd_first_gives_numpys_avx2_floats() -> None:
    pinned = probe("import simcrowd")
    assert pinned["kernels"] == "avx2"
    assert (
        pinned["env"]["MKL_ENABLE_INSTRUCTIONS"] == "AVX2" and pinned["env"]["ATEN_CPU_CAPABILITY"] == "avx2"
    )
    # The same floats as numpy told directly to leave AVX-512 out.
    told = probe("", NPY_DISABLE_CPU_FEATURES=pinned["env"]["NPY_DISABLE_CPU_FEATURES"])
    assert told["kernels"] == "avx2" and told["digest"] == pinned["digest"]
    unpinned = probe("")  # numpy first: the kernels of this CPU
    if unpinned["kernels"] == "avx512":  # only an AVX-512 host shows the difference
        assert unpinned["digest"] != pinned["digest"]


def test_a_users_own_setting_wins_and_numpy_loaded_first_keeps_its_kernels() -> None:
    mine = probe("import simcrowd", NPY_DISABLE_CPU_FEATURES="", MKL_ENABLE_INSTRUCTIONS="AVX512")
    assert (
        mine["env"]["NPY_DISABLE_CPU_FEATURES"] == "" and mine["env"]["MKL_ENABLE_INSTRUCTIONS"] == "AVX512"
    )
    # numpy takes an enable list or a disable list, never both: the user's enable list stands alone.
    enabled = probe("import simcrowd", NPY_ENABLE_CPU_FEATURES="X86_V3")
    assert enabled["env"]["NPY_DISABLE_CPU_FEATURES"] is None
    late = probe("import numpy, simcrowd")
    assert late["env"]["NPY_DISABLE_CPU_FEATURES"] is None  # too late to ask numpy; left alone
    assert late["kernels"] == probe("")["kernels"]


def test_a_cpu_without_avx2_gets_no_avx2_pin_that_would_fault() -> None:
    """OpenBLAS's Haswell core and torch's AVX2 capability are taken as given, without asking the
    CPU: where /proc/cpuinfo lists no avx2 neither is set (the MKL ceiling is harmless)."""
    code = """
import json, os, sys
import simcrowd.core.kernels as k
for name in k.PIN_VARIABLES:
    os.environ.pop(name, None)
for name in ("numpy", "torch"):  # as before they load: the pins apply
    sys.modules.pop(name, None)
k._has_avx2 = lambda: False
k.pin_float_kernels()
print(json.dumps({name: os.environ.get(name) for name in k.PIN_VARIABLES}))
"""
    clean = {k: v for k, v in os.environ.items() if k not in PIN_VARIABLES}
    out = subprocess.run([sys.executable, "-c", code], env=clean, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    env = json.loads(out.stdout)
    assert env["OPENBLAS_CORETYPE"] is None and env["ATEN_CPU_CAPABILITY"] is None
    assert env["MKL_ENABLE_INSTRUCTIONS"] == "AVX2"
