"""The ``run`` and ``gap`` verbs: bad files give exit code 2 with the field named; files of other rooms are handed on."""

from __future__ import annotations

from lurebot_sim.cli import main


def test_run_reports_a_bad_field_and_exits_2(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('[experiment]\nkind = "episodes"\n[condition]\nname = "fish_pairs"\nepisodes = -1\n')
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err
    assert "[condition] episodes" in err and "-1" in err


def test_run_checks_the_rooms_parameter_names(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('[experiment]\nkind = "episodes"\n[condition]\nname = "dli_bp"\n[physics]\nmagnet_strenght = 1.0\n')
    assert main(["run", str(p)]) == 2
    assert "[physics] magnet_strenght: unknown parameter" in capsys.readouterr().err


def test_tracking_validation_files_go_to_the_perception_room(tmp_path, capsys):
    # The perception room validates its own tables: a bogus one comes back as its error, exit code 2.
    p = tmp_path / "tv.toml"
    p.write_text('[experiment]\nkind = "tracking_validation"\n[bogus]\nx = 1\n')
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "bogus" in capsys.readouterr().err


def test_run_fish_pairs_writes_episodes(tmp_path, capsys):
    p = tmp_path / "fp.toml"
    p.write_text('[experiment]\nkind = "episodes"\nseed = 2\n[condition]\nname = "fish_pairs"\nepisodes = 2\n'
                 'duration = 6.0\n[execution]\nworkers = 1\nprogress = false\n')
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 0
    assert sorted(x.name for x in (tmp_path / "o").iterdir()) == [
        ".lurebot-sim-run.json", "fish_pairs_0000.parquet", "fish_pairs_0001.parquet", "manifest.json"]
    assert "2 episode file(s)" in capsys.readouterr().out


def test_gap_refuses_a_file_of_another_kind(tmp_path, capsys):
    p = tmp_path / "fp.toml"
    p.write_text('[experiment]\nkind = "episodes"\n[condition]\nname = "fish_pairs"\n')
    assert main(["gap", "--config", str(p)]) == 2
    assert "needs a 'gap' file" in capsys.readouterr().err


def test_missing_weights_fail_before_any_work(tmp_path, capsys):
    p = tmp_path / "bp.toml"
    p.write_text(f'[experiment]\nkind = "episodes"\n[condition]\nname = "dli_sp"\n[dli]\nweights = "{tmp_path}/none.safetensors"\n')
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "no DLI weights at" in capsys.readouterr().err
    assert not list((tmp_path / "o").glob("*.parquet"))


def test_run_summary_pools_the_workers_totals_and_reads_earlier_episodes(tmp_path, capsys):
    """The closing summary of a DLI-BP run equals point_scores of every written file, whether the episode was
    run now (its totals came back from the worker) or by an earlier run (its file is read)."""
    import re

    from lurebot_sim.runner.scores import point_scores
    from lurebot_sim.trajectories import read_trajectories

    p = tmp_path / "bp.toml"
    p.write_text('[experiment]\nkind = "episodes"\nseed = 5\n[condition]\nname = "dli_bp"\nepisodes = 3\n'
                 'duration = 4.0\n[execution]\nworkers = 1\nprogress = false\n')
    out = tmp_path / "o"

    def summary():
        assert main(["run", str(p), "--out", str(out)]) == 0
        text = capsys.readouterr().out
        m = re.search(r"lure tracking error ([0-9.]+) cm .*slip rate ([0-9.]+) /min \((\d+) slips, (\d+) re-captures\), "
                      r"rejected DLI draws (\d+), PID saturations (\d+)", text)
        assert m, text
        return [float(m[1]), float(m[2]), int(m[3]), int(m[4]), int(m[5]), int(m[6])]

    def expected():
        s = point_scores([read_trajectories(f) for f in sorted(out.glob("dli_bp_*.parquet"))])
        return [round(s["lure_error_cm"], 3), round(s["slip_rate_per_min"], 3), s["slips"], s["recaptures"],
                s["rejected_dli_samples"], s["pid_saturations"]]

    first = summary()
    assert first == expected()
    assert first[4] > 0  # the DLI rejected draws: the counts are read, not defaulted
    (out / "dli_bp_0001.parquet").unlink()  # one episode to run again, two read from disk
    assert summary() == first


def test_a_folder_that_run_wrote_is_read_by_the_verbs_that_take_recordings(tmp_path):
    """``run`` writes manifest.json beside its episodes; the readers of calibrate-fish, train-dli, dli-axes
    and calibrate-twin --target take the folder as it is (they refused the manifest as an unknown format)."""
    from lurebot_sim import cli
    from lurebot_sim.calibration.twin import logs_target
    from lurebot_sim.fish.targets import load_experiments
    from lurebot_sim.trajectories import folder_files

    from pathlib import Path

    exps = Path(__file__).resolve().parents[2] / "experiments"
    fish, bp = tmp_path / "fp", tmp_path / "bp"
    assert cli.main(["run", str(exps / "fish_pairs.toml"), "--episodes", "2", "--duration", "2", "--out", str(fish),
                     "--no-progress"]) == 0
    assert cli.main(["run", str(exps / "dli_bp.toml"), "--episodes", "1", "--duration", "2", "--out", str(bp),
                     "--no-progress"]) == 0
    assert (fish / "manifest.json").is_file() and (bp / "manifest.json").is_file()
    assert [f.name for f in folder_files(fish)] == ["fish_pairs_0000.parquet", "fish_pairs_0001.parquet"]
    assert [x.name for x in load_experiments([fish])] == ["fish_pairs_0000", "fish_pairs_0001"]
    target, _ = logs_target([str(bp)])
    assert target is not None


def test_the_verbs_that_take_a_dli_bp_file_refuse_another_kind_before_any_work(tmp_path, capsys):
    """compare-controllers and fit-estimator run DLI-BP episodes: a file of another condition, a gap or a sweep
    is refused by name before anything is simulated (they ran it, then failed with a KeyError, an
    AttributeError, or fitted the sweep's base point in silence)."""
    from pathlib import Path

    from lurebot_sim import cli

    exps = Path(__file__).resolve().parents[2] / "experiments"
    for f, words in (("fish_pairs.toml", ("'fish_pairs'",)), ("gap.toml", ("kind = 'gap'",)),
                     ("pid_sweep.toml", ("sweep",))):
        for argv in (["compare-controllers", f"a={exps / f}", "--episodes", "2", "--duration", "2",
                      "--out", str(tmp_path / "cc")],
                     ["fit-estimator", str(exps / f), "--episodes", "1", "--duration", "2",
                      "--out", str(tmp_path / "fe" / "x.json")]):
            assert cli.main(argv) == 2, argv
            err = capsys.readouterr().err
            assert f in err and "DLI-BP experiment file" in err and all(w in err for w in words), err
            assert not (tmp_path / "cc").exists() and not (tmp_path / "fe").exists()


def test_a_binary_file_given_as_an_experiment_is_named(tmp_path, capsys):
    from lurebot_sim import cli

    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"[experiment]\nname = \"x\"\n\xf0\x9f\x00\x01")
    assert cli.main(["run", str(bad), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "not a text (UTF-8) TOML file" in err, err


def test_compare_controllers_names_a_bad_tracked_size(tmp_path, capsys):
    from lurebot_sim import cli

    for bad in ("a:x:1", "a:0:10", "a:2:-1", "b:2:10", "a:2"):
        assert cli.main(["compare-controllers", "a=experiments/dli_bp.toml", "--tracked", bad,
                         "--out", str(tmp_path / "c")]) == 2
        err = capsys.readouterr().err
        assert f"got {bad!r}" in err and "EPISODES >= 1" in err, err


def test_gap_quick_refuses_a_full_size_it_would_ignore(tmp_path, capsys):
    from lurebot_sim import cli

    assert cli.main(["gap", "--quick", "--set", "gap.episodes=3", "--out", str(tmp_path / "g")]) == 2
    err = capsys.readouterr().err
    assert "--set gap.episodes=3" in err and "set gap.quick.episodes instead" in err, err
    assert not (tmp_path / "g").exists()
