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


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_experiments_validate(path):
    exp = load_experiment(path)  # every table, the rooms' included (a tracking validation's the perception room's)
    assert exp.name == path.stem or exp.name
    assert exp.kind in ("episodes", "sweep", "gap", "tracking_validation")


def test_shipped_files_cover_each_kind():
    kinds = {load_experiment(p).kind for p in EXPERIMENTS.glob("*.toml")}
    assert {"episodes", "sweep", "gap", "tracking_validation"} <= kinds


def test_defaults_are_filled_and_ints_become_floats():
    exp = validate(_base())
    assert exp.condition.duration == 10.0 and isinstance(exp.condition.duration, float)
    assert exp.tables["condition"]["duration"] == 10.0 and exp.tables["dli"]["frames_per_call"] == 0
    assert exp.behaviour.frames_per_call is None and exp.execution.executor == "local"


def _refused(raw, source: str, words) -> None:
    """``raw`` is refused with a message that starts with ``source`` and names every one of ``words``."""
    with pytest.raises(ConfigError) as info:
        validate(raw, source=source)
    msg = str(info.value)
    assert msg.startswith(f"{source}: ")
    for w in words:
        assert w in msg, (w, msg)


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
    _refused(raw, "bad.toml", words)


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
    (_sweep({"pid.kp_v": {"low": 0.1, "hi": 1.0}}, "random", n_points=3), ["'pid.kp_v': hi: unknown key", "'high'"]),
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
    assert exp.gap_quick == {"episodes": 2} and exp.gap.episodes == 4
    raw["gap"]["conditions"] = ["fish_pairs", "dli_sp", "fish_pairs"]
    with pytest.raises(ConfigError, match="twice"):
        validate(raw)


def test_overrides_are_validated_again():
    exp = validate(_base())
    assert exp.with_overrides({"condition.episodes": 5}).condition.episodes == 5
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
    from lurebot_sim.runner.config import ALLOWED_TABLES, RUNNER_TABLES
    from lurebot_sim.tables import bounds

    doc = (EXPERIMENTS.parent / "docs" / "runner.md").read_text()
    for table in set().union(*(ALLOWED_TABLES[k] for k in ("episodes", "sweep", "gap"))):
        assert f"| {table} |" in doc or f"[{table}]" in doc, table
    for table, cls in RUNNER_TABLES.items():
        for key in bounds(cls):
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


# --------------------------------------------------------------------------- one check, three ways in


def _settings_cases():
    from lurebot_sim.controllers.dli_behaviour import BehaviourConfig
    from lurebot_sim.controllers.pid import PIDConfig, PIDGains
    from lurebot_sim.fish import BurstCoastParams
    from lurebot_sim.physics.firmware import FirmwareConfig
    from lurebot_sim.physics.link import LinkConfig
    from lurebot_sim.runner.config import ConditionTable, ExecutionTable

    return [
        ("pid", "v_max", 5, lambda v: PIDConfig(v_max=v)),
        ("pid", "kd_v", 1.0, lambda v: PIDGains(kd_v=v)),
        ("pid", "derivative_kick", "yes", lambda v: PIDConfig(derivative_kick=v)),
        ("dli", "var_coef", 1.5, lambda v: BehaviourConfig(var_coef=v)),
        ("dli", "rescue_history", "bobi", lambda v: BehaviourConfig(rescue_history=v)),
        ("fish", "p_own_speed", 1.5, lambda v: BurstCoastParams(p_own_speed=v)),
        ("link", "pose_latency", 9, lambda v: LinkConfig(pose_latency=v)),
        ("physics", "max_acceleration", 50.0, lambda v: FirmwareConfig(max_acceleration=v)),
        ("physics", "wheel_deadband", 0.5, lambda v: FirmwareConfig(deadband=v)),  # the table's name of a field
        ("condition", "episodes", 0, lambda v: ConditionTable(name="dli_bp", episodes=v)),
        ("execution", "backend", "gpu", lambda v: ExecutionTable(backend=v)),
    ]


def _toml_value(v):
    return f'"{v}"' if isinstance(v, str) else repr(v)


@pytest.mark.parametrize("case", range(len(_settings_cases())), ids=lambda i: ".".join(_settings_cases()[i][:2]))
def test_python_the_file_and_a_setting_refuse_a_value_with_one_message(tmp_path, case):
    from lurebot_sim.runner.config import apply_settings
    from lurebot_sim.tables import TableError

    table, key, value, build = _settings_cases()[case]
    with pytest.raises(TableError) as py:
        build(value)
    message = py.value.message
    assert str(value) in message or repr(value) in message
    good = '[experiment]\nkind = "episodes"\n[condition]\nname = "dli_bp"\nepisodes = 1\nduration = 1.0\n'
    bad = tmp_path / "bad.toml"
    if table == "condition":
        bad.write_text(good.replace("episodes = 1", f"{key} = {_toml_value(value)}"))
    else:
        bad.write_text(good + f"[{table}]\n{key} = {_toml_value(value)}\n")
    with pytest.raises(ConfigError) as in_file:
        load_experiment(bad)
    assert str(in_file.value) == f"{bad}: [{table}] {key}: {message}"
    (tmp_path / "good.toml").write_text(good)
    exp = load_experiment(tmp_path / "good.toml")
    for apply in (lambda: apply_settings(exp, [f"{table}.{key}={_toml_value(value)}"]),
                  lambda: exp.with_overrides({f"{table}.{key}": value})):
        with pytest.raises(ConfigError) as set_:
            apply()
        assert str(set_.value) == f"{tmp_path / 'good.toml'}: [{table}] {key}: {message}"


def test_pid_v_max_is_one_bound_with_its_reason_from_python_and_a_file():
    from lurebot_sim.controllers.pid import PIDConfig

    with pytest.raises(ValueError, match=r"v_max: must lie in \[0, 1\] m/s \(the firmware caps each wheel at 1 m/s"):
        PIDConfig(v_max=5)
    with pytest.raises(ConfigError, match=r"\[pid\] v_max: must lie in \[0, 1\] m/s \(the firmware caps"):
        validate(_base(pid={"v_max": 5}))
    assert PIDConfig(v_max=0.5).v_max == validate(_base(pid={"v_max": 0.5})).pid.v_max == 0.5


def _reasoned_bounds():
    from lurebot_sim.controllers.dli_behaviour import BehaviourConfig
    from lurebot_sim.controllers.pid import PIDConfig, PIDGains
    from lurebot_sim.controllers.tracking import TrackerConfig
    from lurebot_sim.physics.firmware import FirmwareConfig
    from lurebot_sim.physics.link import LinkConfig
    from lurebot_sim.tables import fields_of

    return [(cls, name, b) for cls in (PIDGains, PIDConfig, BehaviourConfig, TrackerConfig, FirmwareConfig, LinkConfig)
            for name, b in ((n, b) for n, b in fields_of(cls).values()) if b.reason and b.hi is not None]


@pytest.mark.parametrize("cls, name, bound", _reasoned_bounds(), ids=lambda x: getattr(x, "__name__", str(x))[:24])
def test_a_bounds_reason_is_in_its_error(cls, name, bound):
    from lurebot_sim.tables import TableError

    with pytest.raises(TableError) as info:
        cls(**{name: bound.hi + 1})
    assert bound.reason in str(info.value) and name in str(info.value)


def test_settings_are_toml_values_and_a_malformed_one_is_named():
    from lurebot_sim.runner.config import apply_settings

    exp = validate(_base(), source="s.toml")
    got = apply_settings(exp, ["pid.kp_v=1.2", "pid.variant=position", 'dli.rescue_history="spliced"',
                               "condition.episodes=3"])
    assert got.pid.gains.kp_v == 1.2 and got.pid.feedforward == 0.0 and got.behaviour.rescue_history == "spliced"
    assert got.condition.episodes == 3 and got.to_dict()["tables"]["pid"] == {"kp_v": 1.2, "variant": "position"}
    assert got == exp.with_overrides({"pid.kp_v": 1.2, "pid.variant": "position", "dli.rescue_history": "spliced",
                                      "condition.episodes": 3})
    with pytest.raises(ConfigError, match=r"s.toml: setting pid.kp_v: a setting is written TABLE.KEY=VALUE"):
        apply_settings(exp, ["pid.kp_v"])
    with pytest.raises(ConfigError, match=r"s.toml: unknown table \[pdi\] \(did you mean 'pid'\?\)"):
        apply_settings(exp, ["pdi.kp_v=1"])
    with pytest.raises(ConfigError, match=r"s.toml: \[pid\] kp_vv: unknown key \(did you mean 'kp_v'\?\)"):
        apply_settings(exp, ["pid.kp_vv=1"])


def test_a_validated_experiment_holds_the_rooms_dataclasses_and_its_record():
    from lurebot_sim.controllers.pid import PIDConfig, PIDGains
    from lurebot_sim.fish import BurstCoastParams

    exp = validate(_base(pid={"kp_v": 2, "variant": "position"}, fish={"preset": "calovi2018", "gamma_ali": 0.2}))
    assert exp.pid == PIDConfig.position(gains=PIDGains(kp_v=2.0))
    assert exp.fish == BurstCoastParams.calovi2018(gamma_ali=0.2)
    record = exp.to_dict()["tables"]
    assert record["pid"] == {"kp_v": 2, "variant": "position"}  # as the file set it
    assert record["fish"] == {"preset": "calovi2018", "gamma_ali": 0.2} and record["physics"] == {}
    assert validate(exp.file()) == exp and validate(exp.file()).fingerprint() == exp.fingerprint()


# --------------------------------------------------------------------------- tracking_validation files


def _tv(**tables):
    return {"experiment": {"kind": "tracking_validation", "name": "tv"}, **tables}


@pytest.mark.parametrize("raw, words", [
    (_tv(bogus={"x": 1}), ["unknown table [bogus]"]),
    (_tv(episode={"duraton_s": 10.0}), ["[episode] duraton_s: unknown key", "'duration_s'"]),
    (_tv(episode={"duration_s": -1.0}), ["[episode] duration_s", "> 0", "-1.0"]),
    (_tv(episode={"background": "sky"}), ["[episode] background", "'sky'"]),
    (_tv(episode={"dropped_frames": [1, "a"]}), ["[episode] dropped_frames", "a list of integers"]),
    (_tv(tracker={"threshold": 300}), ["[tracker] threshold", "[0, 256]", "300"]),
    (_tv(tracker={"treshold": 3}), ["[tracker] treshold: unknown key", "'threshold'"]),
    (_tv(camera={"exposure": 0.01}), ["[camera]", "exposure"]),
    (_tv(motion={"folow_period": 3.0}), ["[motion] folow_period", "'follow_period'"]),
    (_tv(video={"seconds": "long"}), ["[video] seconds", "'long'"]),
    (_tv(degradation={"conditions": {"x": {"tracker": {"n_targets": 0}}}}),
     ["[degradation] conditions", "row 'x'", "n_targets"]),
], ids=lambda x: x[0] if isinstance(x, list) else None)
def test_tracking_validation_files_are_validated_like_every_other(raw, words):
    _refused(raw, "tv.toml", words)


def test_shipped_tracking_validation_files_validate():
    for path in sorted(EXPERIMENTS.glob("tracking_validation*.toml")):
        exp = load_experiment(path)
        assert exp.kind == "tracking_validation" and exp.name == path.stem


def test_a_toml_file_is_read_or_refused_naming_it(tmp_path):
    import pytest

    from lurebot_sim.tables import read_toml

    good = tmp_path / "good.toml"
    good.write_text('[fish]\npreset = "calovi2018"\n')
    assert read_toml(good) == {"fish": {"preset": "calovi2018"}}
    cases = {"half.toml": b'[fish]\npreset = "calo', "bin.toml": b"[fish]\n\xf0\x9f\x00"}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    with pytest.raises(ValueError, match=r"half\.toml: not valid TOML"):
        read_toml(tmp_path / "half.toml")
    with pytest.raises(ValueError, match=r"bin\.toml: not a text \(UTF-8\) TOML file: byte 7"):
        read_toml(tmp_path / "bin.toml")
    with pytest.raises(ValueError, match="a folder, where a TOML file was expected"):
        read_toml(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"nope\.toml: no such file"):
        read_toml(tmp_path / "nope.toml")


def test_an_override_reaches_a_table_within_a_table():
    import pytest

    from lurebot_sim.runner.config import ConfigError
    from lurebot_sim.runner.gap import default_gap_experiment

    exp = default_gap_experiment()
    quick = exp.with_overrides({"gap.quick.episodes": 3, "gap.quick.duration": 5.0})
    assert quick.gap_quick["episodes"] == 3 and quick.gap_quick["duration"] == 5.0
    assert quick.gap.episodes == exp.gap.episodes  # the full sizes untouched
    with pytest.raises(ConfigError, match=r"\[gap\.quick\] episodes: must be an integer >= 1"):
        exp.with_overrides({"gap.quick.episodes": 0})
    with pytest.raises(ConfigError, match=r"gap\.episodes\.x: gap\.episodes is a value, not a table"):
        exp.with_overrides({"gap.episodes.x": 1})
