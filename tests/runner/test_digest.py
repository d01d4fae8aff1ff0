"""Same seeds, same episodes: a digest of a short run of every condition, compared with the stored one.

Each condition runs through the runner's driver (blocks, lockstep groups and the
episode files as ``lurebot-sim run`` makes them) for a few simulated seconds; every
array of every episode file (positions, headings, each ``extra`` diagnostic) is
hashed bit for bit, and the episode's counters are kept in clear. The stored
digest is ``digest.json`` beside this file. A refactoring must leave it unchanged.

A change of behaviour made on purpose (new default DLI weights, a new fish model
in the renders, a new firmware constant, new library versions in
``constraints.txt``...) regenerates it, and the commit says why::

    python tests/runner/test_digest.py --write

What it guarantees, and where: the bits of an episode depend on the library
versions (MuJoCo, torch, NumPy, numba, OpenCV: ``versions`` in the JSON, the pins
of ``constraints.txt``) and on the kernels each library picks for the CPU. The
digest is therefore computed in a process under the ``avx2`` dispatch profile
(:mod:`lurebot_sim.dispatch`), which every x86-64 CPU with AVX2 runs alike, with
or without AVX-512. Elsewhere (aarch64, another version) it does not apply: the
test skips saying why, except under ``CI=true``, where it fails instead, so that
CI never passes without having compared the digest.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

DIGEST = Path(__file__).with_name("digest.json")
REGENERATE = "python tests/runner/test_digest.py --write"

#: Condition -> (episodes, seconds, extra [condition] keys); small enough for CI, and each one exercises
#: its path through the driver: batched DLI blocks, a lockstep group of two, perception in the loop.
RUNS = {
    "fish_pairs": (2, 6.0, {}),
    "dli_sp": (2, 6.0, {}),
    "dli_ideal": (2, 6.0, {}),
    "dli_bp": (2, 3.0, {"lockstep": 2}),
    "dli_bp_tracked": (1, 1.0, {}),
}


def experiment(condition: str):
    from lurebot_sim.runner.config import validate

    n, seconds, extra = RUNS[condition]
    raw = {"experiment": {"kind": "episodes", "name": f"digest_{condition}", "seed": 7},
           "condition": {"name": condition, "episodes": n, "duration": seconds, **extra},
           "execution": {"workers": 1, "progress": False},
           "dli": {"batch": 2}}
    return validate(raw, source="<digest>")


def _sha(a) -> str:
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    return hashlib.sha256(a.tobytes()).hexdigest()[:20]


def episode_digest(ep) -> dict:
    arrays = {"positions": _sha(ep.positions)}
    if ep.yaw is not None:
        arrays["yaw"] = _sha(ep.yaw)
    for k in sorted(ep.extra):
        arrays[f"extra/{k}"] = _sha(ep.extra[k])
    counts = {k: int(v) for k, v in sorted(ep.metadata.get("counts", {}).items())}
    return {"n_samples": int(ep.n_samples), "dt": float(ep.dt), "agents": list(ep.agents),
            "arrays": arrays, "counts": counts}


#: The dispatch profile the digest is computed under (lurebot_sim.dispatch).
PROFILE = "avx2"
#: The libraries whose versions the digest's bits depend on (distribution names, as in constraints.txt).
LIBRARIES = ("mujoco", "torch", "numpy", "numba", "opencv-python-headless")


def versions() -> dict:
    from importlib.metadata import version

    return {"profile": PROFILE, **{name: version(name) for name in LIBRARIES}}


def compute(conditions=None) -> dict:
    from lurebot_sim.runner.episodes import run_condition
    from lurebot_sim.runner.executors import SerialExecutor
    from lurebot_sim.trajectories import read_trajectories

    out = {}
    for name in conditions or RUNS:
        with tempfile.TemporaryDirectory() as d:
            paths = run_condition(experiment(name), d, executor=SerialExecutor(), progress=False,
                                  log=lambda *a: None)
            out[name] = [episode_digest(read_trajectories(p)) for p in paths]
    return out


def _differences(stored: dict, now: dict) -> list[str]:
    lines = []
    for name in stored:
        for i, (a, b) in enumerate(zip(stored[name], now.get(name, []))):
            for key in ("n_samples", "dt", "agents"):
                if a[key] != b[key]:
                    lines.append(f"{name}[{i}] {key}: stored {a[key]!r}, now {b[key]!r}")
            for k in sorted(set(a["arrays"]) | set(b["arrays"])):
                if a["arrays"].get(k) != b["arrays"].get(k):
                    lines.append(f"{name}[{i}] {k} differs")
            if a["counts"] != b["counts"]:
                lines.append(f"{name}[{i}] counts: stored {a['counts']}, now {b['counts']}")
        if len(stored[name]) != len(now.get(name, [])):
            lines.append(f"{name}: stored {len(stored[name])} episodes, now {len(now.get(name, []))}")
    return lines


def compute_under_profile(conditions=None) -> dict:
    """:func:`compute` in a new process under the digest's dispatch profile (set before NumPy and torch load)."""
    from lurebot_sim import dispatch

    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "digest.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--compute", str(out), *(conditions or [])]
        r = subprocess.run(cmd, env=dispatch.environment(PROFILE), capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            raise RuntimeError(f"computing the digest failed (exit {r.returncode}):\n{r.stderr[-3000:]}")
        return json.loads(out.read_text())


def _not_comparable(stored: dict) -> str | None:
    """Why the stored digest cannot be compared here (None: it can)."""
    from lurebot_sim import dispatch

    reason = dispatch.applicable(PROFILE)
    if reason:
        return f"{reason}: the stored digest holds on x86-64 with AVX2"
    now = versions()
    if stored["versions"] != now:
        diff = {k: (stored["versions"].get(k), now.get(k)) for k in sorted(set(now) | set(stored["versions"]))
                if stored["versions"].get(k) != now.get(k)}
        return (f"the digest was written with other library versions ({', '.join(f'{k}: stored {a}, here {b}' for k, (a, b) in diff.items())}); "
                f"install the pins of constraints.txt to compare it, or regenerate it here with `{REGENERATE}` "
                "(and update constraints.txt) saying why")
    return None


def test_every_condition_reproduces_its_stored_digest():
    import pytest

    from lurebot_sim.dli.model import default_weights_path

    # The weights ship with the package: missing weights are a broken install, not a reason to skip.
    assert default_weights_path().is_file(), f"the shipped DLI weights are missing: {default_weights_path()}"
    stored = json.loads(DIGEST.read_text())
    reason = _not_comparable(stored)
    if reason:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"CI must compare the digest, and cannot here: {reason}")
        pytest.skip(reason)
    now = compute_under_profile(list(stored["conditions"]))
    diff = _differences(stored["conditions"], now)
    assert not diff, ("the episodes differ from the stored digest (tests/runner/digest.json):\n  "
                      + "\n  ".join(diff[:30])
                      + f"\nIf the change of behaviour is intended, regenerate it with `{REGENERATE}` "
                        "and say in the commit message why the episodes changed.")


def main(argv) -> int:
    if argv[1:2] == ["--compute"]:  # the child process of compute_under_profile
        import lurebot_sim  # noqa: F401  (sets the GL backend before MuJoCo loads)

        Path(argv[2]).write_text(json.dumps(compute(argv[3:] or None)))
        return 0
    if argv[1:] != ["--write"]:
        print(f"usage: {REGENERATE}", file=sys.stderr)
        return 2
    import lurebot_sim  # noqa: F401

    DIGEST.write_text(json.dumps({"regenerate": REGENERATE, "versions": versions(), "runs": {
        k: {"episodes": n, "seconds": s, **e} for k, (n, s, e) in RUNS.items()},
        "conditions": compute_under_profile()}, indent=1) + "\n")
    print(f"wrote {DIGEST}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
