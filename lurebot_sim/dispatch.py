"""CPU dispatch: which machine-dependent kernels a process uses, and the profiles that fix them.

The twin's arithmetic runs through libraries that pick their kernels from the
CPU at run time: NumPy's SIMD loops (on AVX-512 machines its float64 ``exp``,
``sin``, ``cos``... use SVML and round differently from the C library), torch's
ATen kernels (``default``, ``avx2``, ``avx512``), MKL's matrix products (per
instruction set, and per thread count), oneDNN, OpenBLAS, OpenCV's dispatched
loops, numba's target CPU and Mesa's llvmpipe vector width. The same episode
therefore has the same bits on two machines only if every one of these made the
same choice on both.

Two claims in this project depend on that, and are kept apart:

* *two paths agree* (a batch of twins and one twin, a lockstep group and a
  batch): both run the same implementation in one process, so they agree on any
  CPU; the suite checks it natively and again under :data:`PROFILES` ``"oldest"``
  (``tests/test_cpu_dispatch.py``).
* *a stored digest* (``tests/runner/digest.json``): bits written on one machine
  and compared on another. It is computed under :data:`PROFILES` ``"avx2"``,
  which every x86-64 CPU with AVX2 (with or without AVX-512) can run, and is
  recorded with the library versions; elsewhere (aarch64, no AVX2) it does not
  apply.

Each profile is a set of environment variables, read by the libraries when they
load: it must be set before NumPy, torch or numba are imported, i.e. in a new
process (:func:`environment`).
"""

from __future__ import annotations

import os
import platform
from typing import Any

#: Threads: one per process, so that no product is split (and rounded) by the thread count.
_ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
               "NUMBA_NUM_THREADS": "1"}

#: name -> (what it fixes, environment). NumPy's and OpenCV's lists of features to disable are completed by
#: :func:`environment` from what each build can dispatch on this CPU (their names change between releases):
#: everything not in :data:`_ALLOWED`.
PROFILES: dict[str, tuple[str, dict[str, str]]] = {
    "avx2": ("AVX2 and FMA everywhere, no AVX-512: what any x86-64 machine with AVX2 computes", {
        "ATEN_CPU_CAPABILITY": "avx2",
        "MKL_CBWR": "AVX2",
        "ONEDNN_MAX_CPU_ISA": "AVX2",
        "OPENBLAS_CORETYPE": "Haswell",
        "NUMBA_CPU_NAME": "haswell",
        "NUMBA_DISABLE_INTEL_SVML": "1",
        "LP_NATIVE_VECTOR_WIDTH": "256",
        **_ONE_THREAD,
    }),
    "oldest": ("the x86-64 baseline kernels of every library (SSE only): an older CPU's dispatch", {
        "ATEN_CPU_CAPABILITY": "default",
        "MKL_CBWR": "COMPATIBLE",
        "ONEDNN_MAX_CPU_ISA": "SSE41",
        "OPENBLAS_CORETYPE": "Prescott",
        "NUMBA_CPU_NAME": "generic",
        "NUMBA_DISABLE_INTEL_SVML": "1",
        "LP_NATIVE_VECTOR_WIDTH": "128",
        **_ONE_THREAD,
    }),
}


#: Dispatch targets each profile keeps, in NumPy's and OpenCV's names.
_ALLOWED = {"avx2": {"numpy": {"X86_V3", "AVX2", "FMA3", "AVX", "F16C", "SSE41", "SSE42", "POPCNT", "SSSE3"},
                     "opencv": {"SSE4.1", "SSE4.2", "AVX", "FP16", "AVX2"}},
            "oldest": {"numpy": set(), "opencv": set()}}


def _numpy_features() -> tuple[list[str], dict[str, bool]]:
    """NumPy's dispatchable features (in its own names) and which the CPU has."""
    from numpy._core import _multiarray_umath as um

    return list(um.__cpu_dispatch__), dict(um.__cpu_features__)


def _opencv_features() -> list[str]:
    """OpenCV's dispatched features this CPU has (``*AVX2`` in its features line; ``?`` marks the absent)."""
    try:
        import cv2
    except ImportError:
        return []
    return [w[1:] for w in cv2.getCPUFeaturesLine().split() if w.startswith("*") and not w.endswith("?")]


def _disable(profile: str) -> dict[str, list[str]]:
    """Per library, the dispatch targets of this machine that ``profile`` turns off."""
    keep = _ALLOWED[profile]
    dispatch, _ = _numpy_features()
    return {"numpy": [f for f in dispatch if f not in keep["numpy"]],
            "opencv": [f for f in _opencv_features() if f not in keep["opencv"]]}


def applicable(profile: str) -> str | None:
    """None if this machine can run ``profile``; else why not (a reason to skip a check that needs it)."""
    if profile not in PROFILES:
        raise ValueError(f"unknown dispatch profile {profile!r}; known: {sorted(PROFILES)}")
    machine = platform.machine().lower()
    if machine not in ("x86_64", "amd64"):
        return f"the {profile!r} dispatch profile is for x86-64; this machine is {platform.machine()}"
    if profile == "avx2":
        _, has = _numpy_features()
        if not (has.get("AVX2") and has.get("FMA3")):
            return "the 'avx2' dispatch profile needs a CPU with AVX2 and FMA; this one has neither"
    return None


def environment(profile: str, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a new process that runs under ``profile`` (``base``: default ``os.environ``)."""
    reason = applicable(profile)
    if reason:
        raise RuntimeError(reason)
    env = dict(os.environ if base is None else base)
    env.update(PROFILES[profile][1])
    disable = _disable(profile)
    for key, names, sep in (("NPY_DISABLE_CPU_FEATURES", disable["numpy"], " "),
                            ("OPENCV_CPU_DISABLE", disable["opencv"], ",")):
        if names:
            env[key] = sep.join(names)
        else:
            env.pop(key, None)
    return env


def signature() -> dict[str, Any]:
    """What this process dispatches to: the CPU's features and each library's choice (for records and errors)."""
    import numpy as np

    dispatch, has = _numpy_features()
    out: dict[str, Any] = {"machine": platform.machine(),
                           "numpy_simd": [f for f in dispatch if has.get(f)],
                           "numpy_disabled": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
                           "numpy": np.__version__}
    try:
        import torch

        out["torch_capability"] = torch.backends.cpu.get_cpu_capability()
        out["torch_threads"] = torch.get_num_threads()
    except ImportError:
        pass
    for key in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "NUMBA_CPU_NAME", "LP_NATIVE_VECTOR_WIDTH"):
        if key in os.environ:
            out[key] = os.environ[key]
    return out
