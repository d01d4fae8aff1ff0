"""What a user installs: the pinned versions match the declared ranges, and a wheel holds and runs everything.

``constraints.txt`` pins the versions the suite passed on (for exact reproduction:
``pip install -c constraints.txt -e ".[test]"``); the declared ranges in
``pyproject.toml`` must admit them, and the stored run digest must have been
written with them. The wheel test builds the package as a user's ``pip install .``
does, installs it in a new environment (the dependencies borrowed from this one,
the source tree out of reach) and runs a shipped experiment that loads a twin
preset, from a folder outside the repository.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _pins() -> dict[str, Version]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        req = Requirement(line)
        spec = list(req.specifier)
        assert len(spec) == 1 and spec[0].operator == "==", f"constraints.txt: {line!r} is not an exact pin"
        pins[canonicalize_name(req.name)] = Version(spec[0].version)
    return pins


def _declared() -> list[Requirement]:
    project = PYPROJECT["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra]
    return reqs


def test_constraints_pin_every_declared_dependency_inside_its_range():
    pins = _pins()
    for req in _declared():
        name = canonicalize_name(req.name)
        assert name in pins, f"constraints.txt has no pin for {req.name} (declared {req})"
        assert req.specifier.contains(pins[name], prereleases=True), \
            f"constraints.txt pins {req.name}=={pins[name]}, outside the declared range {req}"
    # torch: the CPU build on this kind of machine; a newer pin would pull a CUDA build from the registry.
    assert pins["torch"] == Version("2.13.0")


def test_the_stored_digest_was_written_with_the_pinned_versions():
    digest = json.loads((ROOT / "tests" / "runner" / "digest.json").read_text())["versions"]
    pins = _pins()
    for name, version in digest.items():
        if name == "profile":
            continue
        assert Version(version).public == str(pins[canonicalize_name(name)]), \
            f"the digest was written with {name} {version}, constraints.txt pins {pins[canonicalize_name(name)]}"


def _source_files() -> set[str]:
    """Every file the package may open at run time: what its folders hold besides Python sources and caches."""
    mapping = PYPROJECT["tool"]["setuptools"]["package-dir"]
    folders = {"lurebot_sim": ROOT / "lurebot_sim", **{k: ROOT / v for k, v in mapping.items()}}
    out = set()
    for package, folder in folders.items():
        for f in folder.rglob("*"):
            rel = f.relative_to(folder)
            if (f.is_dir() or "__pycache__" in rel.parts or f.suffix in (".pyc", ".nbi", ".nbc")
                    or any(p.endswith(".egg-info") for p in rel.parts)):
                continue
            if any(f.is_relative_to(v) and v != folder for v in folders.values()):
                continue  # a mapped sub-package is listed under its own name
            if f.name.endswith(".ckpt"):  # training checkpoints: never shipped (.gitignore)
                continue
            out.add(f"{package.replace('.', '/')}/{rel.as_posix()}")
    for f in (ROOT / "assets").rglob("*"):
        if f.is_file():
            out.add(f"lurebot_sim/_assets/{f.relative_to(ROOT / 'assets').as_posix()}")
    return out


def _tracked(files: set[str]) -> set[str]:
    """The files among ``files`` that git tracks (an untracked scratch file is not the package's)."""
    r = subprocess.run(["git", "ls-files", "lurebot_sim", "controllers", "assets"], cwd=ROOT, capture_output=True,
                       text=True)
    if r.returncode != 0:
        return files
    tracked = set()
    mapping = {v: k for k, v in PYPROJECT["tool"]["setuptools"]["package-dir"].items()}
    for path in r.stdout.split():
        top, _, rest = path.partition("/")
        if top == "assets":
            tracked.add(f"lurebot_sim/_assets/{rest}")
        elif top in mapping:
            tracked.add(f"{mapping[top].replace('.', '/')}/{rest}")
        else:
            tracked.add(path)
    return files & tracked


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"building the wheel failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    (whl,) = out.glob("lurebot_sim-*.whl")
    return whl


def test_the_wheel_holds_every_file_the_package_opens(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = sorted(_tracked(_source_files()) - names)
    assert not missing, f"the wheel lacks {len(missing)} run-time file(s): {missing[:20]}"
    for package in PYPROJECT["tool"]["setuptools"]["packages"]:
        assert f"{package.replace('.', '/')}/__init__.py" in names, f"the wheel lacks the package {package}"
    for init in (ROOT / "lurebot_sim").rglob("__init__.py"):  # the package list in pyproject.toml is explicit
        rel = init.relative_to(ROOT).as_posix()
        assert rel in names, f"{rel} is missing from the wheel: add its package to pyproject.toml"
    assert "lurebot_sim/controllers/pid.py" in names
    for f in (ROOT / "experiments").glob("*.toml"):  # the experiment files the 2019 rig's fit reads
        assert f"lurebot_sim/_experiments/{f.name}" in names, f.name
    assert not any(n.startswith("controllers/") for n in names)  # no generic top-level package name claimed


def test_a_wheel_install_runs_a_shipped_experiment_with_a_preset_outside_the_repository(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    # The dependencies come from this environment, as plain path entries (its .pth files, among them the
    # editable install of this checkout, are not read from there).
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (Path(site) / "_deps_of_the_test_environment.pth").write_text("\n".join(sorted(ours)) + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    exp = work / "dli_bp_best_paper2024.toml"
    exp.write_text((ROOT / "experiments" / "dli_bp_best_paper2024.toml").read_text())
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LUREBOT_SIM_ASSETS")}
    where = subprocess.run([str(py), "-c", "import lurebot_sim, lurebot_sim.physics.twin_presets as t; "
                            "print(lurebot_sim.__file__); print(t.PRESET_DIR)"],
                           cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert where.returncode == 0, where.stderr[-2000:]
    assert str(venv) in where.stdout and str(ROOT) not in where.stdout, where.stdout
    run = subprocess.run([str(venv / "bin" / "lurebot-sim"), "run", exp.name, "--set", "condition.episodes=1",
                          "--set", "condition.duration=5", "--out", "out", "--no-progress"], cwd=work, env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, f"{run.stdout[-2000:]}\n{run.stderr[-3000:]}"
    episodes = list((work / "out").rglob("*.parquet"))
    assert len(episodes) == 1, sorted(p.name for p in (work / "out").rglob("*"))
    meta = subprocess.run([str(py), "-c", "import sys, json, lurebot_sim; t = lurebot_sim.read_trajectories(sys.argv[1]); "
                           "print(json.dumps(t.metadata['physics_overrides']))", str(episodes[0])],
                          cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert meta.returncode == 0, meta.stderr[-2000:]
    preset = tomllib.loads((ROOT / "lurebot_sim" / "physics" / "presets" / "paper2024.toml").read_text())["physics"]
    assert json.loads(meta.stdout) == preset  # the episode ran on the preset's twin
    # The 2019 rig's behaviours run from the shipped experiment files, which the wheel carries.
    env.pop("LUREBOT_SIM_EXPERIMENTS", None)
    lure = subprocess.run([str(py), "-c", "from lurebot_sim._paths import experiments_dir; "
                           "from lurebot_sim.calibration.ring_lure import experiment; print(experiments_dir()); "
                           "print(experiment('follower', episodes=1, duration=5, seed=1, fish=5).lure.angular_speed)"],
                          cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert lure.returncode == 0, lure.stderr[-2000:]
    folder, speed = lure.stdout.split()
    assert str(venv) in folder and folder.endswith("_experiments"), folder
    shipped = tomllib.loads((ROOT / "experiments" / "plos2019_follower.toml").read_text())["lure"]
    assert float(speed) == shipped["angular_speed"]
