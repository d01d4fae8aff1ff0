"""Experiment files: every shipped file validates, and every kind of bad field fails with a message naming it."""

from __future__ import annotations

from pathlib import Path

import pytest

from lurebot_sim.runner.config import ConfigError, load_experiment, validate

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


def _base(**tables):
    raw = {"experiment": {"kind": "episodes", "seed": 1}, "condition": {"name": "fish_pairs", "episodes": 2, "duration": 10}}
    for k, v in tables.items():
        raw[k] = v
    return raw


@pytest.mark.parametrize("path", sorted(p for p in EXPERIMENTS.glob("*.toml") if not p.name.startswith("tracking_validation")),
                         ids=lambda p: p.name)
def test_shipped_experiments_validate(path):
    exp = load_experiment(path)  # every table, the rooms' included
    assert exp.name
    assert exp.kind in ("episodes", "sweep", "gap")


def test_shipped_files_cover_each_kind():
    kinds = {load_experiment(p).kind for p in EXPERIMENTS.glob("*.toml") if not p.name.startswith("tracking_validation")}
    assert {"episodes", "sweep", "gap"} <= kinds


def test_defaults_are_filled_and_ints_become_floats():
    exp = validate(_base())
    assert exp["condition"]["duration"] == 10.0 and isinstance(exp["condition"]["duration"], float)
    assert exp["dli"]["frames_per_call"] == 0
    assert exp["execution"]["executor"] == "local"


@pytest.mark.parametrize("raw, words", [
    ({"condition": {"name": "fish_pairs"}}, ["[experiment]"]),
    (_base(experiment={"kind": "episode"}), ["[experiment] kind", "'episode'"]),
    (_base(condition={"name": "fish_pairs", "episodes": 0}), ["[condition] episodes", ">= 1", "0"]),
    (_base(condition={"name": "fish_pairs", "duration": -5.0}), ["[condition] duration", "-5.0"]),
    (_base(condition={"name": "fish_pairs", "episodes": 2.5}), ["[condition] episodes", "integer", "2.5"]),
    (_base(condition={"name": "fish_pairs", "episodes": True}), ["[condition] episodes", "True"]),
    (_base(condition={"name": "dli-bp"}), ["[condition] name", "'dli-bp'"]),
    (_base(condition={"episodes": 2}), ["[condition] name", "required"]),
    (_base(condition={"name": "fish_pairs", "episods": 2}), ["[condition] episods", "unknown key", "'episodes'"]),
    (_base(dli={"var_coef": 1.5}), ["[dli] var_coef", "[0, 1]", "1.5"]),
    (_base(dli={"always_current_pos": "yes"}), ["[dli] always_current_pos", "'yes'"]),
    (_base(execution={"executor": "slurm"}), ["[execution] executor", "'slurm'"]),
    (_base(sweep={"method": "grid"}), ["[sweep]", "does not belong"]),
    (_base(pdi={"kp_v": 1.0}), ["[pdi]", "unknown table", "'pid'"]),
    (_base(physics={"magnet": {"a": 1}}), ["[physics] magnet"]),
    (_base(physics={"gap": float("nan")}), ["[physics] gap", "finite"]),
], ids=lambda x: x[0] if isinstance(x, list) else None)
def test_bad_fields_are_named(raw, words):
    with pytest.raises(ConfigError) as info:
        validate(raw, source="bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml")
    for w in words:
        assert w in msg, (w, msg)


def _sweep(params, method="grid", **sweep):
    return {"experiment": {"kind": "sweep"}, "condition": {"name": "dli_bp", "episodes": 1, "duration": 5},
            "sweep": {"method": method, **sweep, "parameters": params}}


@pytest.mark.parametrize("raw, words", [
    (_sweep({}), ["[sweep.parameters]", "at least one"]),
    (_sweep({"kp_v": [1, 2]}), ["'kp_v'", "table.key"]),
    (_sweep({"sweep.n_points": [1, 2]}), ["'sweep.n_points'", "cannot be swept"]),
    (_sweep({"dli.var_coeff": [0, 1]}), ["'dli.var_coeff'", "'var_coef'"]),
    (_sweep({"pid.kp_v": {"low": 1.0, "high": 2.0}}), ["'pid.kp_v'", "grid sweep needs a list"]),
    (_sweep({"pid.kp_v": {"low": 2.0, "high": 1.0}}, "random", n_points=3), ["'pid.kp_v'", "low < high"]),
    (_sweep({"pid.kp_v": {"low": 0.0, "high": 1.0, "log": True}}, "random", n_points=3), ["log range", "low > 0"]),
    (_sweep({"pid.kp_v": {"low": 0.1, "hi": 1.0}}, "random", n_points=3), ["'pid.kp_v'", "'hi'"]),
    (_sweep({"pid.kp_v": {"low": 0.1, "high": 1.0}}, "random"), ["[sweep] n_points", "n_points >= 1"]),
    (_sweep({"pid.kp_v": [1.0]}, objective="speed"), ["[sweep] objective", "'speed'"]),
    ({**_sweep({"pid.kp_v": [1.0]}), "condition": {"name": "fish_pairs"}}, ["[condition] name", "runs the twin"]),
])
def test_bad_sweeps_are_named(raw, words):
    with pytest.raises(ConfigError) as info:
        validate(raw, source="s.toml")
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_gap_quick_table_is_checked():
    raw = {"experiment": {"kind": "gap"}, "gap": {"episodes": 4, "quick": {"episodes": 2, "duraton": 10}}}
    with pytest.raises(ConfigError, match=r"\[gap.quick\] duraton.*'duration'"):
        validate(raw)
    raw["gap"]["quick"] = {"episodes": 2}
    exp = validate(raw)
    assert exp.gap_quick == {"episodes": 2} and exp["gap"]["episodes"] == 4
    raw["gap"]["conditions"] = ["fish_pairs", "dli_sp", "fish_pairs"]
    with pytest.raises(ConfigError, match="twice"):
        validate(raw)


def test_overrides_are_validated_again():
    exp = validate(_base())
    assert exp.with_overrides({"condition.episodes": 5})["condition"]["episodes"] == 5
    with pytest.raises(ConfigError, match=r"\[dli\] var_coef"):
        exp.with_overrides({"dli.var_coef": -0.1})


def test_fingerprint_ignores_where_it_runs_but_not_what():
    a = validate(_sweep({"pid.kp_v": [1.0, 2.0]}))
    b = validate({**_sweep({"pid.kp_v": [1.0, 2.0]}), "execution": {"executor": "dask", "workers": 3}})
    c = validate(_sweep({"pid.kp_v": [1.0, 3.0]}))
    assert a.fingerprint() == b.fingerprint() != c.fingerprint()


def test_toml_syntax_error_names_the_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[experiment\nkind = 'episodes'\n")
    with pytest.raises(ConfigError, match="broken.toml: not valid TOML"):
        load_experiment(p)
    with pytest.raises(ConfigError, match="no such experiment file"):
        load_experiment(tmp_path / "missing.toml")


def test_room_parameter_names_are_checked():
    import lurebot_sim.controllers.pid  # noqa: F401  (the project's own room: fail, never skip)
    with pytest.raises(ConfigError, match=r"\[pid\] kp_vv: unknown key.*'kp_v'"):
        validate(_base(pid={"kp_vv": 1.0}))
    with pytest.raises(ConfigError, match=r"\[fish\].*tau00.*'tau0'"):
        validate(_base(fish={"tau00": 0.8}))


def test_every_key_is_documented():
    from lurebot_sim.runner.config import SCHEMA

    doc = (EXPERIMENTS.parent / "docs" / "runner.md").read_text()
    for table, fields in SCHEMA.items():
        assert f"| {table} |" in doc or f"[{table}]" in doc, table
        for key in fields or {}:
            assert key in doc, f"[{table}] {key} is not in docs/runner.md"


def test_validating_a_file_loads_no_torch():
    """The [physics] table is checked against the model's parameter table (MuJoCo), the DLI's keys without torch."""
    import subprocess
    import sys

    code = ("import sys; from lurebot_sim.runner import load_experiment; "
            f"load_experiment({str(EXPERIMENTS / 'dli_bp.toml')!r}); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
