"""The gap job says what it can resolve: every rung's floor and p-value in the printout, gap.json, the CSV and
the report; --quick says it is a smoke test; --resolve sizes the run; real recordings as the reference."""

from __future__ import annotations

import csv
import gzip
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lurebot_sim
from lurebot_sim import analysis
from lurebot_sim.analysis import floors
from lurebot_sim.runner.conditions import CONDITIONS
from lurebot_sim.runner.config import validate
from lurebot_sim.runner.executors import SerialExecutor
from lurebot_sim.runner.gap import (
    CPU_COST, N_SPLITS, REAL, SMOKE_TEST, default_gap_experiment, describe_sizes, gap_rungs, gap_sizes,
    predicted_cost, run_gap, sizes_to_resolve,
)
from lurebot_sim.trajectories import read_folder
from lurebot_sim.trajectories.synthetic import random_walk_pair

RUMMY = Path(lurebot_sim.__file__).resolve().parents[2] / "shared" / "data" / "rummy_pairs"


def small(conditions, episodes=2, duration=8.0, quick=None, seed=4):
    gap = {"conditions": conditions, "episodes": episodes, "duration": duration, "bootstrap": 20}
    if quick:
        gap["quick"] = quick
    return validate({"experiment": {"kind": "gap", "name": "small", "seed": seed}, "gap": gap,
                     "execution": {"workers": 1, "progress": False}})


def run_small(exp, out, **kw):
    lines = []
    summary = run_gap(exp, out, executor=SerialExecutor(), log=lines.append, n_perm=200, **kw)
    return summary, "\n".join(map(str, lines))


def check_rung_words(row, text):
    """The printout's words for a rung agree with its p-value."""
    line = next(l for l in text.splitlines() if l.strip().startswith(row["gap"] + " "))
    assert f"p = " in line and "floor" in line and "p95" in line and "excess" in line
    if row["p_value"] < analysis.ALPHA:
        assert "resolved" in line and "within its floor" not in line
    else:
        assert "within its floor" in line
    return line


def test_printout_json_csv_and_report_carry_floors_and_p_values(tmp_path):
    exp = small(["fish_pairs", "dli_ideal", "dli_bp"])
    summary, text = run_small(exp, tmp_path)
    gaps = {g["gap"]: g for g in summary["gaps"]}
    assert set(gaps) == {"model", "physics", "total"}
    assert gaps["model"]["a"] == "fish_pairs" and gaps["total"]["a"] == "fish_pairs"  # the virtual fish: the default reference
    eps = {c: read_folder(tmp_path / "episodes" / c) for c in ("fish_pairs", "dli_ideal", "dli_bp")}
    for name, a, b in (("model", "fish_pairs", "dli_ideal"), ("physics", "dli_ideal", "dli_bp")):
        r = gaps[name]
        # The floor is the analysis room's permutation floor of exactly these two sides (another seed, so
        # another draw of partitions: 2 + 2 units of 8 s have 6 partitions, 200 draws put the mean within ~0.01).
        c = analysis.compare(eps[a], eps[b], n_boot=2, n_perm=2000, seed=99)
        assert r["H"] == pytest.approx(c.mean, rel=1e-12)
        assert r["floor_mean"] == pytest.approx(c.floor_mean(), abs=0.02)
        assert 0 < r["floor_mean"] <= r["floor_p95"] <= 1
        assert r["excess"] == pytest.approx(r["H"] - r["floor_mean"], abs=1e-12)
        assert 0 < r["p_value"] <= 1 and r["resolved"] == (r["p_value"] < analysis.ALPHA)
        assert set(r["per_observable_floor_p95"]) == set(r["per_observable"])
        check_rung_words(r, text)
    # Beside every distance to the reference, the reference's split-half floor.
    sh = analysis.split_half(eps["fish_pairs"], n_splits=N_SPLITS, seed=exp.seed)
    assert gaps["model"]["split_half"]["mean"] == pytest.approx(sh.mean, rel=1e-12)
    assert "split_half" not in gaps["physics"]
    assert "split-half floor of 1 fish pairs" in text
    saved = json.loads((tmp_path / "gap.json").read_text())
    assert [g["floor_p95"] for g in saved["gaps"]] == pytest.approx([g["floor_p95"] for g in summary["gaps"]])
    assert "smoke_test" not in saved and SMOKE_TEST not in text
    assert saved["predicted"]["cpu_total"] == pytest.approx(predicted_cost(gap_sizes(exp), 1)["cpu_total"])
    with open(tmp_path / "gap_ladder.csv") as f:
        rows = list(csv.DictReader(f))
    mean_rows = {r["gap"]: r for r in rows if r["observable"] == "mean"}
    assert float(mean_rows["physics"]["floor_p95"]) == pytest.approx(gaps["physics"]["floor_p95"], rel=1e-5)
    assert float(mean_rows["physics"]["p_value"]) == pytest.approx(gaps["physics"]["p_value"], rel=1e-5)
    md = (tmp_path / "report.md").read_text()
    assert "| gap | compared | H ± SE | floor mean | floor p95 | excess | p |" in md
    assert SMOKE_TEST not in md


def test_quick_is_a_smoke_test_without_errors_it_cannot_have(tmp_path):
    # One episode a side in --quick: no bootstrap SE (NaN with its reason), and the run says it is a smoke test.
    exp = small(["fish_pairs", "dli_sp", "dli_ideal"], quick={"episodes": 1, "duration": 8.0, "bootstrap": 10})
    summary, text = run_small(exp, tmp_path, quick=True)
    assert text.splitlines()[0] == SMOKE_TEST
    r = next(g for g in summary["gaps"] if g["gap"] == "model")
    assert r["n_episodes"] == [1, 1]
    assert math.isnan(r["H_se"]) and "1 episode" in r["se_note"]
    line = check_rung_words(r, text)
    assert "±" not in line and "(no SE)" in line
    assert all(math.isnan(v) for v in r["per_observable_se"].values())
    saved = json.loads((tmp_path / "gap.json").read_text())
    assert saved["smoke_test"] == SMOKE_TEST and saved["quick"] is True
    md = (tmp_path / "report.md").read_text()
    assert md.splitlines()[0] == f"# lurebot-sim gap report — {SMOKE_TEST}"
    assert "no bootstrap SE" in md
    with open(tmp_path / "gap_ladder.csv") as f:
        assert {row["smoke_test"] for row in csv.DictReader(f)} == {"True"}


def test_default_sizes_resolve_every_rung():
    """The built-in (= shipped) sizes put every rung's predicted p95 floor at most half the gap worth reporting:
    0.05 on the model and physics rungs, 0.10 on the perception and total rungs (docs/analysis.md)."""
    g = gap_sizes(default_gap_experiment())
    side = {n: g["episodes"] * g["duration"] for n in g["conditions"]}
    side["dli_bp_tracked"] = g["tracked_episodes"] * g["tracked_duration"]
    worth = {"model": 0.05, "physics": 0.05, "perception": 0.10, "total": 0.10}
    for name, a, b in gap_rungs(g["conditions"]):
        p95 = floors.floor_p95(side[a], side[b], floors.FLOOR_COEF[a], floors.FLOOR_COEF[b])
        assert p95 <= worth[name] / 2, (name, p95)
    # --quick resolves nothing worth reporting: its floors are above half of 0.10 on every rung.
    q = gap_sizes(default_gap_experiment(), quick=True)
    qs = {n: q["episodes"] * q["duration"] for n in q["conditions"]}
    qs["dli_bp_tracked"] = q["tracked_episodes"] * q["tracked_duration"]
    for name, a, b in gap_rungs(q["conditions"]):
        assert floors.floor_p95(qs[a], qs[b], floors.FLOOR_COEF[a], floors.FLOOR_COEF[b]) > 0.05


def test_resolve_sizes_are_the_fewest_episodes_that_resolve():
    s = sizes_to_resolve(0.04)
    t = s["episodes"] * s["duration"]
    c = floors.FLOOR_COEF

    def worst(seconds):
        return max(floors.floor_p95(seconds, seconds, c["fish_pairs"], c["dli_ideal"]),
                   floors.floor_p95(seconds, seconds, c["dli_ideal"], c["dli_bp"]))

    assert worst(t) <= 0.02 < worst(t - s["duration"])  # one episode fewer would not resolve 0.04
    tt = s["tracked_episodes"] * s["tracked_duration"]
    assert floors.floor_p95(t, tt, c["dli_bp"], c["dli_bp_tracked"]) <= 0.02
    assert floors.floor_p95(t, tt - s["tracked_duration"], c["dli_bp"], c["dli_bp_tracked"]) > 0.02


def test_resolve_prints_sizes_and_wall_time_before_starting(tmp_path):
    # The reference path does not exist: the command stops before simulating anything, after printing the sizes.
    r = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", "gap", "--resolve", "0.05", "--resolve-perception",
                        "0.10", "--workers", "2", "--out", str(tmp_path / "o"), "--reference", str(tmp_path / "none")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and f"reference: {tmp_path / 'none'} does not exist" in r.stderr
    s = floors.ladder_sizes(0.05, perception_h=0.10)
    assert f"sizes: {s['episodes']} × 600 s per condition, {s['tracked_episodes']} × 300 s tracked" in r.stdout
    cost = sum(CPU_COST[n] * (s["tracked_episodes"] * 300 if n == "dli_bp_tracked" else s["episodes"] * 600)
               for n in gap_sizes(default_gap_experiment())["conditions"])
    assert f"predicted cost: {cost:.0f} CPU-s, about {cost / 2 / 60:.1f} min wall on 2 cores" in r.stdout
    assert f"model {s['p95']['model']:.3f}" in r.stdout
    assert r.stdout.index("sizes:") < len(r.stdout)
    assert describe_sizes(dict(gap_sizes(default_gap_experiment()), **{k: s[k] for k in (
        "episodes", "duration", "tracked_episodes", "tracked_duration")}), 2) in r.stdout
    bad = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", "gap", "--resolve", "0.05", "--quick"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--resolve and --quick" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", "gap", "--fps", "30", "--out", str(tmp_path / "p")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--fps applies to --reference files only" in bad.stderr


def write_idtracker(path, ep, centre=(700.0, 600.0), m_per_px=0.25 / 330):
    """An episode as idTracker text output (px, y down, gzip), the format of the real pair recordings."""
    px = np.empty_like(ep.positions)
    px[..., 0] = centre[0] + ep.positions[..., 0] / m_per_px
    px[..., 1] = centre[1] - ep.positions[..., 1] / m_per_px
    rows = ["X1\tY1\tProbId1\tX2\tY2\tProbId2"]
    rows += ["\t".join(f"{v:.2f}" for v in (r[0, 0], r[0, 1])) + "\tNaN\t"
             + "\t".join(f"{v:.2f}" for v in (r[1, 0], r[1, 1])) + "\tNaN" for r in px]
    path.write_bytes(gzip.compress(("\n".join(rows) + "\n").encode()))


def test_real_recordings_as_the_reference(tmp_path):
    data = tmp_path / "real"
    data.mkdir()
    for i, ep in enumerate(random_walk_pair(120.0, dt=1 / 30, substeps=1, seed=3, n_episodes=3)):
        write_idtracker(data / f"exp{i}.txt.gz", ep)
    exp = small(["fish_pairs", "dli_sp", "dli_ideal"])
    summary, text = run_small(exp, tmp_path / "out", reference=[data], reference_options={"fps": 30})
    gaps = {g["gap"]: g for g in summary["gaps"]}
    assert set(gaps) == {"fish", "model"}  # no DLI-BP: no physics, perception or total rung
    assert gaps["model"]["a"] == REAL and gaps["fish"] == {**gaps["fish"], "a": REAL, "b": "fish_pairs"}
    # The reference is what the project's readers and preprocessing make of the files, read here independently.
    real = [lurebot_sim.trajectories.preprocess(lurebot_sim.read_trajectories(p, fps=30))[0]
            for p in sorted(data.iterdir())]
    # Each simulated condition is observed as the recordings were before it is compared with them.
    from lurebot_sim.trajectories.observe import observe_like

    ideal, counts = observe_like(read_folder(tmp_path / "out" / "episodes" / "dli_ideal"), real)
    c = analysis.compare(real, ideal, n_boot=2, n_perm=0)
    assert gaps["model"]["H"] == pytest.approx(c.mean, rel=1e-9)
    assert summary["observation"]["dli_ideal"] == counts and counts["observation"] == "as recorded"
    assert set(summary["observation"]) == {"fish_pairs", "dli_sp", "dli_ideal"}
    assert "observed as the recordings were" in (tmp_path / "out" / "report.md").read_text()
    sh = analysis.split_half(real, n_splits=N_SPLITS, seed=exp.seed)
    for r in gaps.values():  # split-half floor and size-matched floor beside every distance to the real set
        assert r["split_half"]["mean"] == pytest.approx(sh.mean, rel=1e-9)
        assert r["split_half"]["n_episodes"] == 3
        assert 0 < r["floor_mean"] <= r["floor_p95"]
        check_rung_words(r, text)
    assert "split-half floor of 0 real pairs" in text
    assert summary["reference"] == REAL and summary["reference_data"]["episodes"] == 3
    md = (tmp_path / "out" / "report.md").read_text()
    assert "0 real pairs" in md and "split-half of the reference" in md


def test_two_real_experiments_as_the_reference(tmp_path):
    if not RUMMY.is_dir():
        pytest.skip(f"real pair recordings not found at {RUMMY} (../shared/data/rummy_pairs, not shipped)")
    exp = small(["fish_pairs"], episodes=2, duration=120.0)
    summary, text = run_small(exp, tmp_path, reference=[RUMMY / "one.txt.gz", RUMMY / "three.txt.gz"],
                              reference_options={"fps": 30})
    (r,) = summary["gaps"]
    assert r["gap"] == "fish" and r["a"] == REAL and r["n_episodes"] == [2, 2]
    assert r["seconds"][0] > 2 * 2400  # two experiments of about an hour, most of it usable
    assert r["split_half"]["n_episodes"] == 2 and math.isfinite(r["split_half"]["mean"])
    assert 0 < r["floor_mean"] <= r["floor_p95"] < 1
    check_rung_words(r, text)


def test_rungs_to_the_real_pairs_use_the_observed_conditions_the_twins_own_rungs_the_recorded_ones():
    from lurebot_sim.runner.gap import ladder

    def eps(seed):
        return random_walk_pair(300.0, dt=0.12, substeps=1, seed=seed, n_episodes=2)

    recorded = {"dli_ideal": eps(1), "dli_bp": eps(2)}
    observed = {REAL: eps(3), "dli_ideal": eps(4), "dli_bp": eps(5)}  # stand-ins: other episodes than recorded
    rows = {r["gap"]: r for r in ladder(observed, n_boot=2, seed=0, n_perm=0, recorded={REAL: observed[REAL],
                                                                                       **recorded})}
    assert set(rows) == {"model", "physics", "total"}
    same = lambda r, a, b: r["H"] == pytest.approx(analysis.compare(a, b, n_boot=2, n_perm=0).mean, rel=1e-12)  # noqa: E731
    assert same(rows["model"], observed[REAL], observed["dli_ideal"])
    assert same(rows["total"], observed[REAL], observed["dli_bp"])
    assert same(rows["physics"], recorded["dli_ideal"], recorded["dli_bp"])
    assert not same(rows["physics"], observed["dli_ideal"], observed["dli_bp"])


def test_the_ladder_says_which_error_model_a_modelled_rung_ran_and_whether_it_held():
    from types import SimpleNamespace

    from lurebot_sim.runner.gap import format_summary, perception_models

    v = {"H_mean": 0.027, "H_mean_se": 0.010, "floor_p95_mean": 0.026, "within_floor": False, "episodes": [77, 77]}
    eps = {"dli_bp": [SimpleNamespace(metadata={})],
           "dli_bp_modelled": [SimpleNamespace(metadata={"perception_model": {
               "modelled": True, "model_file": "error_model_best.json", "validation": v}})]}
    got = perception_models(eps)
    assert list(got) == ["dli_bp_modelled"]
    assert "error_model_best.json" in got["dli_bp_modelled"] and "NOT within it" in got["dli_bp_modelled"]
    assert "0.027 ± 0.010" in got["dli_bp_modelled"] and "p95 0.026" in got["dli_bp_modelled"]
    v["within_floor"] = True
    assert perception_models(eps)["dli_bp_modelled"].endswith("within it")
    text = format_summary({"gaps": [], "physics": {}, "skipped": {}, "perception_models": perception_models(eps)})
    assert "DLI-BP-modelled" in text and "error_model_best.json" in text
    # a rung larger than the validation is said to be beyond it; one within its size is not
    v["seconds"] = [23100.0, 23100.0]
    eps["dli_bp_modelled"] = [SimpleNamespace(metadata=eps["dli_bp_modelled"][0].metadata, duration=300.0)
                              for _ in range(100)]
    assert "30000 s of modelled episodes exceed the validation's 23100 s" in perception_models(eps)["dli_bp_modelled"]
    eps["dli_bp_modelled"] = eps["dli_bp_modelled"][:77]
    assert "exceed" not in perception_models(eps)["dli_bp_modelled"]
