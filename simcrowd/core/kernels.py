"""The same floats on every x86 host: the numeric libraries' kernels pinned to AVX2.

numpy picks its float64 ``exp``, ``log``, ``arctan2``, ``power`` ... kernels by CPU when it is
imported, and its AVX-512 ones round differently from its AVX2 ones (by an ulp or so). A closed
loop amplifies that: on an AVX-512 host a seeded MPC episode took 38.3 s where it takes 25.3 s on
an AVX2 one (``bench/forecast_clock.py``, corridor-20, seed 0). OpenBLAS, torch and MKL choose
their kernels by CPU too (torch's differ in ``softmax`` there, which nothing here uses yet). So
before any of them loads, ``simcrowd`` asks for the AVX2 kernels, which every x86-64 host this runs
on has; an environment variable the user set wins (``NPY_DISABLE_CPU_FEATURES=""`` turns the
numpy pin off, as a numpy built with AVX-512 in its baseline needs: it refuses to disable those).
A library loaded before ``import simcrowd`` keeps the kernels it chose: :func:`float_kernels` says
which numpy runs.
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
from importlib import metadata


def _numpy_avx512_features() -> str:
    """numpy's names for its AVX-512 dispatch targets (renamed to x86-64 levels in numpy 2.4)."""
    try:
        major, minor = (int(p) for p in metadata.version("numpy").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return ""
    if (major, minor) >= (2, 4):
        return "X86_V4 AVX512_ICL AVX512_SPR"
    return "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR"


def _has_avx2() -> bool:
    """Whether this Linux host's CPU flags list AVX2 (False where they cannot be read)."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx2" in line for line in f)
    except OSError:
        return False


def pin_float_kernels() -> None:
    """Ask numpy, OpenBLAS, torch and MKL for their AVX2 kernels, where they have not loaded yet
    (x86 only: the names are x86's)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return
    # numpy refuses a disable list beside the user's own enable list.
    if "numpy" not in sys.modules and not os.environ.get("NPY_ENABLE_CPU_FEATURES"):
        features = _numpy_avx512_features()
        if features:
            os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", features)
        if _has_avx2():  # a forced Haswell core on a CPU without AVX2 would die on its first product
            os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")  # numpy's BLAS, loaded with it
    if "torch" not in sys.modules:
        if _has_avx2():  # torch takes the capability as given, without asking the CPU
            os.environ.setdefault("ATEN_CPU_CAPABILITY", "avx2")  # torch's element-wise kernels
        os.environ.setdefault("MKL_ENABLE_INSTRUCTIONS", "AVX2")  # its matrix products (a ceiling)


PIN_VARIABLES = (
    "NPY_DISABLE_CPU_FEATURES",
    "OPENBLAS_CORETYPE",
    "ATEN_CPU_CAPABILITY",
    "MKL_ENABLE_INSTRUCTIONS",
)


def kernel_pins() -> dict[str, str]:
    """The pins this process runs with, for worker processes that do not inherit its environment."""
    return {k: os.environ[k] for k in PIN_VARIABLES if k in os.environ}


def float_kernels() -> str:
    """``"avx512"`` where numpy runs its AVX-512 kernels, else ``"avx2"`` (or older)."""
    import numpy

    core = "numpy._core" if int(numpy.__version__.split(".")[0]) >= 2 else "numpy.core"
    features = importlib.import_module(f"{core}._multiarray_umath").__cpu_features__
    return "avx512" if features.get("X86_V4", features.get("AVX512_SKX")) else "avx2"


pin_float_kernels()  # on import: `import simcrowd` imports this module first
