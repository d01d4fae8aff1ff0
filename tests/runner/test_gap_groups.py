"""The group ladder: fish groups -> DLI-ideal in a group -> DLI-BP in a group, its N and arena the reference's.

A reference made of the model's own episodes (virtual fish groups of another seed) must sit within the fish
rung's floor; a reference of another N than ``[gap] agents``, pairs given to the group ladder, a ladder mixing
pair and group rungs and an arena other than the reference's are refused by name, before any simulation.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lurebot_sim import analysis
from lurebot_sim.analysis.observables import GROUP_KEYS, PAIR_KEYS
from lurebot_sim.runner.config import load_experiment, validate
from lurebot_sim.runner.executors import SerialExecutor
from lurebot_sim.runner.gap import (
    DEFAULT_GAP_GROUPS, NO_TRACKED_GROUP, REAL_GROUPS, default_gap_experiment, gap_rungs, ladder_experiments, run_gap,
)
from lurebot_sim.trajectories import read_folder
from lurebot_sim.walls import RING_2019

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
GROUP_TABLES = {"twin": {"preset": "plos2019"}, "fish": {"preset": "zebrafish_groups"},
                "dli": {"weights": "dli_groups_pair", "selection": "closest", "batch": 4},
                "execution": {"workers": 1, "progress": False}}


def group_gap(agents=0, episodes=2, duration=30.0, seed=5, **tables):
    raw = {"experiment": {"kind": "gap", "name": "tiny_groups", "seed": seed},
           "gap": {"conditions": ["fish_groups", "dli_ideal_groups", "dli_bp_groups"], "agents": agents,
                   "episodes": episodes, "duration": duration, "bootstrap": 20}, **GROUP_TABLES}
    raw.update(tables)
    return validate(raw, source="<tiny group ladder>")


@pytest.fixture(scope="module")
def model_reference(tmp_path_factory):
    """Three 60 s episodes of four calibrated virtual zebrafish in the ring corridor (seed 99): the model's own."""
    from lurebot_sim.runner.episodes import run_condition

    out = tmp_path_factory.mktemp("model_reference")
    exp = validate({"experiment": {"kind": "episodes", "name": "ref", "seed": 99},
                    "condition": {"name": "fish_groups", "episodes": 3, "duration": 60.0, "fish": 4},
                    "fish": {"preset": "zebrafish_groups"}, "execution": {"workers": 1, "progress": False}})
    run_condition(exp, out, executor=SerialExecutor(), log=lambda *a: None)
    return out


def test_builtin_group_ladder_is_the_shipped_file():
    shipped = load_experiment(EXPERIMENTS / "gap_groups.toml")
    builtin = default_gap_experiment(groups=True)
    assert shipped.tables == builtin.tables and shipped.gap_quick == builtin.gap_quick
    assert shipped.seed == DEFAULT_GAP_GROUPS["experiment"]["seed"]
    assert [r[0] for r in gap_rungs(shipped.gap.conditions)] == ["model", "physics", "total"]
    assert [r[0] for r in gap_rungs([REAL_GROUPS, *shipped.gap.conditions])] == ["fish", "model", "physics", "total"]


def test_rungs_hold_n_individuals():
    rungs = ladder_experiments(group_gap(agents=5), agents=5)
    assert {n: r.condition.fish for n, r in rungs.items()} == {"fish_groups": 5, "dli_ideal_groups": 4,
                                                              "dli_bp_groups": 4}
    assert len({r.seed for r in rungs.values()}) == 3


def test_model_against_its_own_episodes_stays_within_floors(tmp_path, model_reference):
    exp = group_gap(episodes=2, duration=30.0)
    lines = []
    summary = run_gap(exp, tmp_path, executor=SerialExecutor(), log=lines.append, n_perm=200,
                      reference=model_reference)
    assert summary["agents"] == 4 and summary["reference"] == REAL_GROUPS
    eps = {c: read_folder(tmp_path / "episodes" / c) for c in ("fish_groups", "dli_ideal_groups", "dli_bp_groups")}
    # N and the arena come from the reference: 4 fish; one lure (or DLI agent) among 3 fish; the ring's walls.
    assert eps["fish_groups"][0].agents == ("fish0", "fish1", "fish2", "fish3")
    assert eps["dli_ideal_groups"][0].agents == ("dli", "fish0", "fish1", "fish2")
    assert eps["dli_bp_groups"][0].agents == ("lure", "robot", "fish0", "fish1", "fish2")
    for name, group in eps.items():
        for ep in group:
            assert len(ep.analysed_agents()) == 4, name
            w = ep.walls
            assert (w.outer, w.inner) == pytest.approx((RING_2019.outer, RING_2019.inner), abs=1e-6), name
    fish = eps["dli_ideal_groups"][0].positions[:, 1:]
    r = np.hypot(fish[..., 0], fish[..., 1])
    assert np.nanmin(r) >= RING_2019.inner - 1e-9 and np.nanmax(r) <= RING_2019.outer + 1e-9
    gaps = {g["gap"]: g for g in summary["gaps"]}
    assert set(gaps) == {"fish", "model", "physics", "total"}
    assert set(gaps["fish"]["per_observable"]) == set(PAIR_KEYS) | set(GROUP_KEYS)
    # The model against its own episodes: within the floor of these sizes, and the comparison is the analysis
    # room's over the pair and group observables.
    f = gaps["fish"]
    assert f["p_value"] >= analysis.ALPHA and not f["resolved"]
    ref = read_folder(model_reference)
    c = analysis.compare(ref, eps["fish_groups"], n_boot=2, n_perm=0, observables=PAIR_KEYS + GROUP_KEYS)
    assert f["H"] == pytest.approx(c.mean, rel=1e-9)
    assert "split_half" in gaps["model"] and "split_half" not in gaps["physics"]
    assert summary["skipped"] == {"dli_bp_tracked": NO_TRACKED_GROUP}
    report = (tmp_path / "report.md").read_text()
    assert "0 real groups" in report and "Group observables" in report and "TrackedObserver" in report
    assert json.loads((tmp_path / "gap.json").read_text())["agents"] == 4
    assert "group ladder: 4 individuals per episode" in "\n".join(map(str, lines))


def test_a_wrong_n_is_refused_by_name(tmp_path, model_reference):
    with pytest.raises(ValueError, match=r"\[gap\] agents = 5: the reference's groups hold 4 individuals"):
        run_gap(group_gap(agents=5), tmp_path, executor=SerialExecutor(), log=lambda *a: None,
                reference=model_reference)
    assert not (tmp_path / "episodes").exists()  # refused before any work


def test_pairs_to_the_group_ladder_and_mixed_ladders_are_refused(tmp_path):
    from lurebot_sim.trajectories import write_trajectories
    from lurebot_sim.trajectories.synthetic import random_walk_pair

    for i in range(2):
        write_trajectories(tmp_path / "pairs" / f"p{i}.parquet", random_walk_pair(duration=30.0, seed=i)[0])
    with pytest.raises(ValueError, match=r"hold 2 individuals, but \[gap\] conditions .* are the group ladder"):
        run_gap(group_gap(), tmp_path / "out", executor=SerialExecutor(), log=lambda *a: None,
                reference=tmp_path / "pairs")
    with pytest.raises(ValueError, match="mixes the pair ladder"):
        gap_rungs(["fish_pairs", "dli_ideal_groups"])


def test_an_arena_other_than_the_references_is_refused(tmp_path, model_reference):
    from lurebot_sim.runner.episodes import run_condition

    exp = group_gap(twin={"preset": "plos2019", "arena": "disc"})
    with pytest.raises(ValueError, match=r"\[twin\] arena: the twin's arena Walls\(outer=0.25, inner=0.0\)"):
        run_gap(exp, tmp_path, executor=SerialExecutor(), log=lambda *a: None, reference=model_reference)
    # groups of four in BOBI's disc (the default fish): not the ladder's ring corridor
    disc = validate({"experiment": {"kind": "episodes", "name": "disc", "seed": 1},
                     "condition": {"name": "fish_groups", "episodes": 2, "duration": 12.0, "fish": 4},
                     "execution": {"workers": 1, "progress": False}})
    run_condition(disc, tmp_path / "disc", executor=SerialExecutor(), log=lambda *a: None)
    with pytest.raises(ValueError, match=r"the reference \(.*\): its arena Walls\(outer=0.25, inner=0.0\) is not"):
        run_gap(group_gap(), tmp_path / "out", executor=SerialExecutor(), log=lambda *a: None,
                reference=tmp_path / "disc")
    assert not (tmp_path / "out" / "episodes").exists()


GROUPS = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "groups" / "fish_only"


@pytest.mark.skipif(not GROUPS.is_dir(), reason=f"the real zebrafish groups are not at {GROUPS} (../shared/data)")
def test_real_group_trials_select_the_group_ladder_by_their_n(tmp_path):
    """Real data: a folder of trial folders is read as one episode per trial (6 zebrafish, the ring corridor, the
    group preprocessing), and the command runs the group ladder of their N, refusing another N by name."""
    import subprocess
    import sys

    from lurebot_sim.runner.gap import _ladder_for, group_size, read_reference

    real, info = read_reference(GROUPS, fps=15, log=lambda *a: None)
    assert info["episodes"] == 8 and all(ep.n_agents == 6 and ep.dt == pytest.approx(0.12) for ep in real)
    assert all(ep.walls == RING_2019 for ep in real)
    exp = _ladder_for(None, real, log=lambda *a: None)
    assert list(exp.gap.conditions) == DEFAULT_GAP_GROUPS["gap"]["conditions"] and group_size(exp, real) == 6
    r = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", "gap", "--reference", str(GROUPS), "--fps", "15",
                        "--quick", "--set", "gap.agents=5", "--out", str(tmp_path / "o"), "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "[gap] agents = 5: the reference's groups hold 6 individuals" in r.stderr
