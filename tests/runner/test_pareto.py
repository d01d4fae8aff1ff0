"""The NSGA-II sweep (runner/pareto.py): its front against brute force, its resume from the table, its files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lurebot_sim.runner.config import ConfigError, validate
from lurebot_sim.runner.executors import SerialExecutor
from lurebot_sim.runner.pareto import dominates, pareto_front, parse_design
from lurebot_sim.runner.sweep import param_column, run_sweep


def test_front_is_the_brute_force_non_dominated_set():
    rng = np.random.default_rng(5)
    vals = rng.uniform(size=(60, 3))
    vals[7] = vals[3]            # a tie: neither dominates the other
    rows = [{"point_id": f"p{i}", "status": "ok", "a": v[0], "b": v[1], "c": v[2]} for i, v in enumerate(vals)]
    rows.append({"point_id": "bad", "status": "unstable", "a": None, "b": None, "c": None})
    rows.append({"point_id": "nan", "status": "ok", "a": math.nan, "b": 0.0, "c": 0.0})
    got = {r["point_id"] for r in pareto_front(rows, ["a", "b", "c"])}
    le = (vals[:, None, :] <= vals[None, :, :]).all(axis=2)
    lt = (vals[:, None, :] < vals[None, :, :]).any(axis=2)
    dominated = (le & lt).any(axis=0)      # column j dominated by some row i
    assert got == {f"p{i}" for i in np.flatnonzero(~dominated)}
    assert ("p3" in got) == ("p7" in got)
    assert dominates([1, 2], [1, 3]) and not dominates([1, 2], [1, 2]) and not dominates([0, 3], [1, 2])


def _zdt(exp_dict, point, context):
    """A stand-in for a sweep point: two conflicting objectives of (x, y) and a third that only y sets."""
    x, y = point.params["pid.kp_v"], point.params["pid.kp_w"]
    row = {"point_id": point.point_id, **{param_column(k): v for k, v in point.params.items()}}
    f1 = x / 4.0
    row.update(physics_gap_h=f1, slip_rate_per_min=(1 + y) * (1 - math.sqrt(f1)), lure_error_cm=y,
               status="ok", reason="", wall_s=0.0, host="h", pid=0, finished_at="")
    return row


def _raw(n_points=12, **pareto):
    return {"experiment": {"kind": "sweep", "name": "p", "seed": 11},
            "condition": {"name": "dli_bp", "episodes": 1, "duration": 1.0},
            "sweep": {"method": "nsga2", "n_points": n_points,
                      "parameters": {"pid.kp_v": {"low": 0.0, "high": 4.0}, "pid.kp_w": {"low": 0.0, "high": 1.0}}},
            "pareto": {"population": 4, **pareto},
            "execution": {"workers": 1, "progress": False}}


def test_nsga2_sweep_resumes_and_writes_its_front(tmp_path):
    pytest.importorskip("optuna")
    exp = validate(_raw())
    first = run_sweep(exp, tmp_path, executor=SerialExecutor(), evaluate=_zdt, log=lambda *a: None)
    rows = first.table.rows
    assert [r["point_id"] for r in rows] == [f"n{i:05d}" for i in range(12)]
    assert [int(r["generation"]) for r in rows] == [0] * 4 + [1] * 4 + [2] * 4
    front = (tmp_path / "pareto.csv").read_text().splitlines()
    want = {r["point_id"] for r in pareto_front(rows, ["physics_gap_h", "slip_rate_per_min", "lure_error_cm"])}
    assert {line.split(",")[0] for line in front[1:]} == want
    assert (tmp_path / "pareto.png").stat().st_size > 0
    # As if killed after six trials: a rerun keeps those rows and runs exactly the six missing ones.
    csv = tmp_path / "sweep.csv"
    lines = csv.read_text().splitlines(keepends=True)
    csv.write_text("".join(lines[:7]))
    logs = []
    again = run_sweep(exp, tmp_path, executor=SerialExecutor(), evaluate=_zdt, log=logs.append)
    assert any("6 of 12 trials already done" in m for m in logs)
    assert csv.read_text().startswith("".join(lines[:7]))
    assert again.n_run == 6 and len(again.table.rows) == 12
    gens = [int(r["generation"]) for r in again.table.rows]
    assert gens[:6] == [0, 0, 0, 0, 1, 1] and gens[6:] == [1, 1, 2, 2, 2, 2]


def test_nsga2_does_not_run_a_point_twice(tmp_path):
    """Two values of each of two parameters: NSGA-II's generations repeat points, each of which runs once."""
    pytest.importorskip("optuna")
    raw = _raw(n_points=12)
    raw["sweep"]["parameters"] = {"pid.kp_v": [1.0, 2.0], "pid.kp_w": [0.25, 0.5]}
    exp = validate(raw)
    ran = []

    def counting(exp_dict, point, context):
        ran.append(dict(point.params))
        return _zdt(exp_dict, point, context)

    rows = run_sweep(exp, tmp_path, executor=SerialExecutor(), evaluate=counting, log=lambda *a: None).table.rows
    assert len(rows) == 12
    assert len(ran) == len({tuple(sorted(p.items())) for p in ran}) <= 4  # each distinct point run once
    again = [r for r in rows if (r["reason"] or "").startswith("the same parameters as")]
    assert len(again) == 12 - len(ran)
    by_id = {r["point_id"]: r for r in rows}
    for r in again:
        first = by_id[r["reason"].split()[4].rstrip(":")]
        assert not first["reason"] and r["wall_s"] == 0.0
        for k in ("param:pid.kp_v", "param:pid.kp_w", "physics_gap_h", "slip_rate_per_min", "lure_error_cm"):
            assert r[k] == first[k]


def test_pareto_table_is_checked():
    with pytest.raises(ConfigError, match=r"\[pareto\] objectives.*unknown score"):
        validate(_raw(objectives=["physics_gap_h", "speed"]))
    with pytest.raises(ConfigError, match=r"\[pareto\] population"):
        validate(_raw(population=1))
    raw = _raw()
    raw["sweep"]["method"] = "optuna"
    with pytest.raises(ConfigError, match=r"\[pareto\].*NSGA-II"):
        validate(raw)


def test_design_strings():
    assert parse_design("pp=experiments/dli_bp_best.toml,controller.kind=\"pure_pursuit\",controller.lead=0.1") == (
        "pp", "experiments/dli_bp_best.toml", {"controller.kind": "pure_pursuit", "controller.lead": 0.1})
    assert parse_design("bobi=experiments/dli_bp.toml") == ("bobi", "experiments/dli_bp.toml", {})
    # a TOML inline table or array is one setting: its commas do not split the design
    assert parse_design('g=experiments/dli_bp.toml,perception.tracker={lure_offset_gain=0.3,max_coast_frames=9},'
                        'x.names=["a,b", "c"]') == (
        "g", "experiments/dli_bp.toml",
        {"perception.tracker": {"lure_offset_gain": 0.3, "max_coast_frames": 9}, "x.names": ["a,b", "c"]})
    with pytest.raises(ValueError, match="NAME=FILE"):
        parse_design("experiments/dli_bp.toml")


def test_a_sweep_through_the_camera_names_its_gap_the_physics_and_perception_gap():
    from lurebot_sim.runner.plots import score_label

    raw = _raw()
    assert score_label("physics_gap_h", validate(raw)) == "physics gap H vs DLI-ideal"
    raw["condition"]["name"] = "dli_bp_tracked"
    assert score_label("physics_gap_h", validate(raw)) == "physics + perception gap H vs DLI-ideal"
    assert score_label("slip_rate_per_min", validate(raw)) == "slips per minute"
