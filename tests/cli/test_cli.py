"""The command line: every verb is wired to a module that really implements it, and the flags every verb
shares are spelt, defaulted and checked alike (lurebot_sim/cliflags.py)."""

import argparse
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from lurebot_sim import cli, cliflags

ROOT = Path(__file__).resolve().parents[2]
#: Verbs that run an experiment file: their --seed and --workers default to the file's.
EXPERIMENT_VERBS = {"gap", "run", "compare-controllers", "fit-estimator"}
#: Verbs that run for minutes to hours at their default sizes: a progress bar, and --no-progress.
LONG_VERBS = {"gap", "run", "train-dli", "calibrate-fish", "calibrate-twin", "compare-controllers", "bench",
              "dli-heldout", "check-physics", "crowd"}
#: Verbs whose tables --set reaches.
SET_VERBS = {"gap", "run", "compare-controllers", "calibrate-twin", "loop"}
#: Verbs that resume what --out holds of their own results (--fresh starts over).
RESUMING_VERBS = {"gap", "run", "compare-controllers", "calibrate-twin", "calibrate-fish", "train-dli"}
#: Verbs that only print.
PRINTING_VERBS = {"check-physics", "check-fish", "pair-structure", "dli-axes"}
#: The smallest arguments each verb parses (none of them is read before --out is checked).
ARGS = {"run": ["experiments/fish_pairs.toml"], "fit-estimator": ["experiments/dli_bp_best.toml"], "report": ["x.parquet"], "calibrate-fish": ["data"],
        "track": ["v.avi"], "compare-controllers": ["a=experiments/dli_bp.toml"],
        "dli-heldout": ["data", "--test", "x"], "realism": ["measure", "v.avi"], "check-physics": ["figures"],
        "pair-structure": ["data", "--calibration", "c.toml"], "dli-axes": ["data"],
        "peer": ["ours", "theirs"]}


def actions(verb):
    """option string -> action of the verb's parser (and of its sub-commands)."""
    out = {}

    def walk(p):
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub in a.choices.values():
                    walk(sub)
            for s in a.option_strings:
                out[s] = a
    walk(cli.verb_parser(verb))
    return out


def out_specs(verb):
    """The --out of the verb's parser, or of each of its sub-commands."""
    p = cli.verb_parser(verb)
    subs = [s for a in p._actions if isinstance(a, argparse._SubParsersAction) for s in a.choices.values()]
    return [q.get_default("_out") for q in [p, *subs] if q.get_default("_out")]


@pytest.mark.parametrize("verb", sorted(cli.VERBS))
def test_every_verb_has_an_implementation(verb):
    module = importlib.import_module(cli.VERBS[verb][0])
    assert callable(getattr(module, "configure", None)), f"{verb}: no configure(parser)"
    assert callable(getattr(module, "run", None)), f"{verb}: no run(args)"


@pytest.mark.parametrize("verb", sorted(cli.VERBS))
def test_every_verb_prints_its_help(verb):
    out = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", verb, "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"lurebot-sim {verb}" in out.stdout


def test_unknown_verb_is_refused_by_name():
    out = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", "frobnicate"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "frobnicate" in out.stderr


@pytest.mark.parametrize("verb", sorted(cli.VERBS))
def test_the_shared_flags_have_one_spelling_and_one_default(verb):
    a = actions(verb)
    for old in cliflags.RENAMED:
        assert old not in a, f"{verb}: {old} is spelt {cliflags.RENAMED[old]} now"
    assert "--json" not in a and "--jobs" not in a, f"{verb}: results go to --out"
    if verb in PRINTING_VERBS:
        assert "--out" not in a
    else:
        default = a["--out"].default
        assert (default is None) if verb == "run" else default.startswith(f"runs/{verb}"), default
        assert a["--fresh"].default is False
        assert {s.resumable for s in out_specs(verb)} == {verb in RESUMING_VERBS}
    if "--seed" in a:
        assert a["--seed"].type is cliflags.nonneg
        assert a["--seed"].default == (None if verb in EXPERIMENT_VERBS else 0)
    if "--workers" in a:
        assert a["--workers"].type is cliflags.nonneg
        assert a["--workers"].default == (None if verb in EXPERIMENT_VERBS - {"compare-controllers"} else 1)
    if "--n-boot" in a:
        assert a["--n-boot"].default == cliflags.N_BOOT and a["--n-boot"].type is cliflags.count
    assert ("--no-progress" in a) == (verb in LONG_VERBS)
    assert ("--set" in a) == (verb in SET_VERBS)
    if "--set" in a:
        assert isinstance(a["--set"], argparse._AppendAction) and a["--set"].dest == "settings"


def _record(folder, verb, finished=True):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / cliflags.RECORD).write_text(json.dumps({"verb": verb, "finished": finished}))
    (folder / "results.txt").write_text("an earlier run's results")


def _refused(verb, out, capsys, monkeypatch, *extra):
    """The verb with --out ``out``: refused with status 2 before its module's run() starts."""
    module = importlib.import_module(cli.VERBS[verb][0])

    def work(args):
        raise AssertionError(f"{verb} started its work with --out {out}")

    monkeypatch.setattr(module, "run", work)
    monkeypatch.chdir(ROOT)
    before = sorted(Path(out).rglob("*")) if Path(out).is_dir() else None
    assert cli.main([verb, *ARGS.get(verb, []), "--out", str(out), *extra]) == 2
    after = sorted(Path(out).rglob("*")) if Path(out).is_dir() else None
    assert before == after, "a refused run changed --out"
    return capsys.readouterr().err


@pytest.mark.parametrize("verb", sorted(set(cli.VERBS) - PRINTING_VERBS))
def test_out_is_checked_before_any_work(verb, tmp_path, capsys, monkeypatch):
    suffix = out_specs(verb)[0].suffix
    if suffix:  # one file: a folder there, the wrong suffix, a file under a file
        (tmp_path / f"w{suffix}").mkdir()
        assert "is a folder" in _refused(verb, tmp_path / f"w{suffix}", capsys, monkeypatch)
        assert f"must end in {suffix}" in _refused(verb, tmp_path / "w.txt", capsys, monkeypatch)
        (tmp_path / "f").write_text("x")
        assert str(tmp_path / "f") in _refused(verb, tmp_path / "f" / f"w{suffix}", capsys, monkeypatch)
        return
    # another verb's results, even with --fresh
    other = "report" if verb != "report" else "fidelity"
    _record(tmp_path / "other", other)
    for extra in ((), ("--fresh",)):
        err = _refused(verb, tmp_path / "other", capsys, monkeypatch, *extra)
        assert f"lurebot-sim {other}" in err and "another --out" in err
    # a file where the folder should be, and a folder that cannot be made
    (tmp_path / "f").write_text("x")
    assert "not a folder" in _refused(verb, tmp_path / "f", capsys, monkeypatch)
    assert str(tmp_path / "f") in _refused(verb, tmp_path / "f" / "sub", capsys, monkeypatch)
    if verb not in RESUMING_VERBS:  # a finished run of its own, and files of no run: --fresh or another --out
        _record(tmp_path / "mine", verb)
        err = _refused(verb, tmp_path / "mine", capsys, monkeypatch)
        assert "--fresh" in err and "another --out" in err
        (tmp_path / "stray").mkdir()
        (tmp_path / "stray" / "notes.txt").write_text("mine")
        err = _refused(verb, tmp_path / "stray", capsys, monkeypatch)
        assert "--fresh writes beside them" in err and "left as they are" in err, err


def test_a_finished_run_is_recorded_and_an_interrupted_one_can_start_again(tmp_path, capsys, monkeypatch):
    from lurebot_sim.loop import loop_cli

    out = tmp_path / "loop"
    calls = []

    def interrupted(args):
        Path(args.out).mkdir()
        (Path(args.out) / "partial.json").write_text("{}")
        calls.append("interrupted")
        raise KeyboardInterrupt

    monkeypatch.setattr(loop_cli, "run", interrupted)
    assert cli.main(["loop", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and str(out) in err and "same command" in err
    assert json.loads((out / cliflags.RECORD).read_text())["finished"] is False
    monkeypatch.setattr(loop_cli, "run", lambda args: calls.append("done") or 0)
    assert cli.main(["loop", "--out", str(out)]) == 0  # an unfinished run of its own starts again
    rec = json.loads((out / cliflags.RECORD).read_text())
    assert rec["verb"] == "loop" and rec["finished"] is True
    assert cli.main(["loop", "--out", str(out)]) == 2 and "--fresh" in capsys.readouterr().err
    assert cli.main(["loop", "--out", str(out), "--fresh"]) == 0
    assert calls == ["interrupted", "done", "done"]


def test_a_resuming_verb_says_what_is_kept_on_ctrl_c(tmp_path, capsys, monkeypatch):
    from lurebot_sim.calibration import twin

    def interrupted_after_a_trial(args):
        Path(args.out).mkdir()
        (Path(args.out) / "study.journal").write_text("a trial")
        raise KeyboardInterrupt

    monkeypatch.setattr(twin, "run", interrupted_after_a_trial)
    assert cli.main(["calibrate-twin", "--out", str(tmp_path / "t")]) == 130
    err = capsys.readouterr().err
    assert f"kept in {tmp_path / 't'}" in err and "same command continues" in err and "--fresh" in err


def test_an_interrupted_verb_does_not_claim_results_it_has_not_kept(tmp_path, capsys, monkeypatch):
    from lurebot_sim.dli import train_cli

    out = tmp_path / "w" / "dli.safetensors"
    monkeypatch.setattr(train_cli, "run", lambda args: (_ for _ in ()).throw(KeyboardInterrupt))
    assert cli.main(["train-dli", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "before any result was kept" in err and "kept in" not in err, err

    def after_an_epoch(args):
        args._kept = tmp_path / "w" / "dli.ckpt"
        args._kept.parent.mkdir(exist_ok=True)
        args._kept.write_text("an epoch")
        raise KeyboardInterrupt

    monkeypatch.setattr(train_cli, "run", after_an_epoch)
    assert cli.main(["train-dli", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert f"kept in {tmp_path / 'w' / 'dli.ckpt'}" in err and "same command continues" in err, err


def test_old_spellings_still_run_recorded_commands(capsys):
    assert cliflags.modernise(["train-dli", "--threads", "1", "--resume", "--jobs=2", "--boot", "5"]) == [
        "train-dli", "--workers", "1", "--workers=2", "--n-boot", "5"]
    err = capsys.readouterr().err
    assert "--threads is now --workers" in err and "--resume is the default now" in err


@pytest.mark.parametrize("item, words", [
    ("condition.episodez=2", ("fish_pairs.toml", "[condition] episodez", "did you mean 'episodes'")),
    ("condition.episodes=-1", ("fish_pairs.toml", "[condition] episodes", "-1")),
    ("conditon.episodes=2", ("fish_pairs.toml", "[conditon]", "did you mean 'condition'")),
    ("pid.kp_v=abc", ("[pid] kp_v", "'abc'")),
    ("episodes=2", ("'episodes=2'", "TABLE.KEY=VALUE")),
])
def test_set_names_the_file_table_key_and_value(item, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    out = tmp_path / "o"
    assert cli.main(["run", "experiments/fish_pairs.toml", "--out", str(out), "--set", item]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert f"--set {item}" in err or "TABLE.KEY" in err
    assert not out.exists()


def test_set_reaches_the_experiment_of_every_verb_that_runs_one(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert cli.main(["gap", "--out", str(tmp_path / "g"), "--set", "gap.episodez=3"]) == 2
    assert "[gap] episodez" in capsys.readouterr().err
    assert cli.main(["compare-controllers", "a=experiments/dli_bp.toml", "--out", str(tmp_path / "c"),
                     "--set", "pid.kp_vv=1"]) == 2
    assert "kp_vv" in capsys.readouterr().err
    assert cli.main(["calibrate-twin", "--out", str(tmp_path / "t"), "--set", "physics.magnet_gap=0.02"]) == 2
    assert "[physics]" in capsys.readouterr().err
    from lurebot_sim.runner import run_cli

    seen = []
    monkeypatch.setattr(run_cli, "guarded", lambda work, args: work())
    monkeypatch.setattr(run_cli, "_episodes", lambda exp, out, fresh: seen.append(exp) or 0)
    assert cli.main(["run", "experiments/fish_pairs.toml", "--out", str(tmp_path / "r"), "--seed", "9",
                     "--workers", "1", "--set", "condition.episodes=3", "--set", "condition.duration=2.5"]) == 0
    (exp,) = seen
    assert exp.seed == 9 and exp.execution.workers == 1 and exp.execution.progress is False
    assert exp.condition.episodes == 3 and exp.condition.duration == 2.5
    seen.clear()
    assert cli.main(["run", "experiments/fish_pairs.toml", "--out", str(tmp_path / "r2"), "--episodes", "2",
                     "--duration", "4"]) == 0
    assert seen[0].condition.episodes == 2 and seen[0].condition.duration == 4.0
    assert cli.main(["run", "experiments/gap.toml", "--out", str(tmp_path / "r3"), "--episodes", "2"]) == 2
    assert "--episodes and --duration are a condition's" in capsys.readouterr().err


def test_set_values_are_toml_and_a_bare_word_is_a_string():
    assert cliflags.settings(["pid.kp_v=1.5", "pid.derivative_kick=true", "controller.kind=pure_pursuit",
                              'dli.weights="dli_virtual"', "gap.conditions=['fish_pairs', 'dli_sp']"]) == {
        "pid.kp_v": 1.5, "pid.derivative_kick": True, "controller.kind": "pure_pursuit",
        "dli.weights": "dli_virtual", "gap.conditions": ["fish_pairs", "dli_sp"]}
    with pytest.raises(cliflags.FlagError, match=r"\[pdi\].*did you mean 'pid'"):
        cliflags.settings(["pdi.kp_v=1"], ("pid", "dli"))


@pytest.mark.parametrize("argv, words", [
    (["fidelity", "--episodes", "1"], ("--episodes", ">= 2")),
    (["report", "x", "--n-boot", "0"], ("--n-boot", ">= 1")),
    (["train-dli", "--val-fraction", "1.5"], ("--val-fraction", "fraction")),
    (["check-physics", "endurance", "--hours", "-1"], ("--hours", "positive")),
    (["gap", "--workers", "-2"], ("--workers", ">= 0")),
    (["gap", "--resolve", "nan"], ("--resolve", "positive")),
])
def test_absurd_sizes_are_refused_by_the_parser(argv, words, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err


def test_bench_only_refuses_a_word_that_names_no_section_before_any_work(tmp_path):
    out = tmp_path / "b"
    res = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", "bench", "--only", "runner", "batch", "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert "batch" in res.stderr and "runner" in res.stderr and "perception" in res.stderr  # the sections are named
    assert not out.exists()  # refused before --out was made or any section ran
    from lurebot_sim import bench
    assert bench.chosen_sections(["runner"]) == ["lurebot_sim.runner.bench"]
    assert bench.chosen_sections(None) == bench.SECTIONS


def test_a_folder_given_for_a_file_is_named_not_a_traceback(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    assert cli.main(["track", str(folder), "--out", str(tmp_path / "t")]) == 2
    assert f"{folder}: a folder, where a file was expected" in capsys.readouterr().err
    from lurebot_sim.calibration import ring_lure

    def reads_a_folder(args):
        raise NotADirectoryError(f"{folder}/Despotic_model is not a folder of trials")

    monkeypatch.setattr(ring_lure, "run", reads_a_folder)
    assert cli.main(["calibrate-twin", "--rig", "plos2019", "--target", str(folder), "--out", str(tmp_path / "c")]) == 2
    assert "Despotic_model is not a folder of trials" in capsys.readouterr().err


@pytest.mark.parametrize("argv, words", [
    (["check-fish", "--hours", "1e9"], ("--hours", "at most 1000 h")),
    (["train-dli", "--hours", "1e9"], ("--hours", "at most 1000 h")),
    (["calibrate-fish", "data", "--sim-hours", "1e9"], ("--sim-hours", "at most 1000 h")),
    (["loop", "--duration", "1e12"], ("--duration", "of simulated time")),
    (["crowd", "--seconds", "1e12"], ("--seconds", "at most 3600 s", "rendered")),
    (["realism", "compare", "--seconds", "1e12"], ("--seconds", "rendered")),
    (["fit-estimator", "experiments/dli_bp_best.toml", "--duration", "1e12"], ("--duration", "rendered")),
    (["check-physics", "endurance", "--hours", "1e12"], ("--hours", "at most 1000 h")),
    (["fidelity", "--episodes", "1000000000", "--minutes", "0.01"], ("--episodes 1000000000 x --minutes 0.01",)),
    (["calibrate-twin", "--episodes", "100000", "--duration", "600"], ("--episodes 100000 x --duration 600",)),
])
def test_an_absurd_simulated_time_is_refused_before_any_work(argv, words, tmp_path, capsys):
    out = ["--out", str(tmp_path / ("o.safetensors" if argv[0] == "train-dli" else "o.toml" if argv[0] == "calibrate-fish"
                                    else "o.json" if argv[0] == "fit-estimator" else "o"))]
    assert cli.main(argv + ([] if argv[0] in PRINTING_VERBS else out)) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("argv, words", [
    (["train-dli", "--val-fraction", "0"], ("--val-fraction", "(0, 1)")),
    (["report", "x.parquet", "--max-gap", "-1"], ("--max-gap", ">= 0")),
    (["track", "v.avi", "--video-seconds", "-1"], ("--video-seconds", ">= 0")),
])
def test_a_flag_is_refused_by_its_parser_as_the_work_would_refuse_it(argv, words, tmp_path, capsys):
    assert cli.main(argv + ["--out", str(tmp_path / ("o.safetensors" if argv[0] == "train-dli" else "o"))]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err


def test_track_names_a_bad_camera_or_tracker_setting_with_what_it_takes(tmp_path, capsys):
    episode = tmp_path / "e.parquet"
    episode.write_bytes(b"PAR1")  # read only after the settings are checked
    for flag, value, takes in (("--camera", "realistc", "'ideal', 'realistic' or a JSON object"),
                               ("--tracker", "{bad", "a JSON object of settings")):
        rc = cli.main(["track", str(episode), flag, value, "--out", str(tmp_path / "t")])
        err = capsys.readouterr().err
        assert rc == 2 and f"{flag} {value!r}: takes {takes}" in err, err


def test_calibrate_fish_checks_start_and_folds_before_reading_the_data(tmp_path, capsys):
    out = tmp_path / "c" / "f.toml"
    assert cli.main(["calibrate-fish", "no_such_data", "--start", str(tmp_path / "nope.toml"), "--out", str(out)]) == 2
    assert "--start" in capsys.readouterr().err
    assert cli.main(["calibrate-fish", "no_such_data", "--folds", "1", "--out", str(out)]) == 2
    assert "--folds" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_report_refuses_an_unknown_reference_before_reading_any_recording(tmp_path, capsys, monkeypatch):
    from lurebot_sim.trajectories import recordings

    def not_read(*a, **k):
        raise AssertionError("a recording was read before --reference was checked")

    monkeypatch.setattr(recordings, "load_recordings", not_read)
    files = [tmp_path / "a.parquet", tmp_path / "b.parquet"]
    for f in files:
        f.write_bytes(b"")  # never read
    assert cli.main(["report", *map(str, files), "--reference", "zz", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "--reference 'zz' is not a condition" in err and "['a', 'b']" in err, err
