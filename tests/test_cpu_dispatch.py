"""Equality claims that must hold on any CPU: the ``bitwise`` tests again, under the oldest kernels of every library.

Two paths that must agree (a batch and one twin, a lockstep group and a batch)
run one implementation in one process, so their agreement cannot depend on the
kernels a library picks for the CPU. The suite runs them natively; this module
runs them once more in a process whose NumPy, torch, MKL, oneDNN, OpenBLAS,
OpenCV, numba and llvmpipe are forced to their baseline kernels
(:data:`lurebot_sim.dispatch.PROFILES` ``"oldest"``), the dispatch of an older
CPU. A claim that held only for one CPU's kernels fails here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lurebot_sim import dispatch

ROOT = Path(__file__).resolve().parent.parent


def _run(code: str, env: dict[str, str]) -> str:
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def _native() -> dict[str, str]:
    """This process's environment, one thread per library (the runner's setting), kernels as the CPU picks them."""
    return {**os.environ, **{k: v for k, v in dispatch.PROFILES["oldest"][1].items() if k.endswith("_NUM_THREADS")}}


def test_the_oldest_profile_changes_what_the_libraries_dispatch():
    """The forced run is not the native one: torch, NumPy and MKL take their baseline kernels, which round otherwise."""
    reason = dispatch.applicable("oldest")
    if reason:
        pytest.skip(reason)
    forced = json.loads(_run("import json, lurebot_sim.dispatch as d; print(json.dumps(d.signature()))",
                             dispatch.environment("oldest")))
    assert forced["torch_capability"] == "DEFAULT", forced
    assert forced["numpy_simd"] == [], forced
    assert forced["MKL_CBWR"] == "COMPATIBLE" and forced["torch_threads"] == 1, forced
    net = ("import numpy as np, torch, lurebot_sim; from lurebot_sim.dli.model import load_weights; "
           "m = load_weights(None); x = np.random.default_rng(3).normal(size=(64, 5, 11)) * 0.3; "
           "print(m.predict(x)[0].tobytes().hex())")
    if _run(net, _native()) == _run(net, dispatch.environment("oldest")):
        pytest.skip("this CPU's native kernels give the baseline kernels' bits: the forced run checks nothing more")


def test_every_bitwise_claim_holds_under_the_oldest_dispatch():
    reason = dispatch.applicable("oldest")
    if reason:
        pytest.skip(reason)
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-m", "bitwise", "-p", "no:cacheprovider", "tests"],
                       env=dispatch.environment("oldest"), capture_output=True, text=True, timeout=1800, cwd=ROOT)
    tail = r.stdout[-3000:] + r.stderr[-1000:]
    assert r.returncode == 0, f"a bitwise claim fails under the oldest CPU dispatch:\n{tail}"
    assert " passed" in r.stdout and " failed" not in r.stdout, tail
