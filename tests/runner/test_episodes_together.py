"""DLI-BP episodes stepped together: each episode is the one it is with its lockstep group alone, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

#: Two paths that must give the same bits: checked natively and under an older CPU dispatch (tests/test_cpu_dispatch.py).
pytestmark = pytest.mark.bitwise

pytest.importorskip("torch")

from lurebot_sim.runner.closed_loop import run_closed_loop, run_episodes  # noqa: E402
from lurebot_sim.runner.config import validate  # noqa: E402
from lurebot_sim.runner.seeds import episode_seeds  # noqa: E402

#: Metadata that measures the run, not the episode.
TIMING = {"wall_seconds", "thread_cpu_seconds", "real_time_factor", "cpu_real_time_factor", "source"}


def _exp(duration=8.0, lockstep=1, physics=None, pid=None, dli=None, name="batch_check"):
    raw = {"experiment": {"kind": "episodes", "name": name, "seed": 5},
           "condition": {"name": "dli_bp", "episodes": 4, "duration": duration, "lockstep": lockstep},
           "execution": {"workers": 1, "progress": False},
           "physics": physics or {}, "pid": pid or {}, "dli": dli or {}}
    return validate(raw, source="<batch test>")


def _same(a, b, what):
    assert a.n_samples == b.n_samples and a.dt == b.dt and a.agents == b.agents, what
    np.testing.assert_array_equal(a.positions, b.positions, err_msg=f"{what}: positions")
    np.testing.assert_array_equal(a.yaw, b.yaw, err_msg=f"{what}: yaw")
    assert sorted(a.extra) == sorted(b.extra), what
    for k in a.extra:
        np.testing.assert_array_equal(a.extra[k], b.extra[k], err_msg=f"{what}: extra/{k}")
    ma = {k: v for k, v in a.metadata.items() if k not in TIMING}
    mb = {k: v for k, v in b.metadata.items() if k not in TIMING}
    assert ma.get("counts") == mb.get("counts"), f"{what}: counts"
    assert ma == mb, f"{what}: metadata"


def test_lockstep_groups_stepped_together_are_each_group_alone(tmp_path):
    """Four episodes in two lockstep groups of two: stepped together, each is what its group gives alone."""
    exp = _exp(lockstep=2)
    seeds = episode_seeds(exp.seed, 4)
    (tmp_path / "single").mkdir()
    (tmp_path / "batch").mkdir()
    paths = [tmp_path / "single" / f"ep{i}" for i in range(4)]
    single = (run_episodes(exp, [0, 1], seeds[:2], [None, paths[1]])
              + run_episodes(exp, [2, 3], seeds[2:], [None, paths[3]]))
    paths = [tmp_path / "batch" / f"ep{i}" for i in range(4)]
    batch = run_episodes(exp, [0, 1, 2, 3], seeds, paths=[None, paths[1], None, paths[3]])
    for i, (s, b) in enumerate(zip(single, batch)):
        assert not isinstance(s, BaseException), s
        assert not isinstance(b, BaseException), b
        _same(s, b, f"episode {i}")
        assert b.metadata["lockstep"] == 2
    # The episodes did what they should: the DLI drove the robot, the lure followed, the fish swam.
    ep = batch[0]
    assert np.isfinite(ep.extra["goal"][-1]).all() and ep.extra["dli_goal_sent"].sum() >= 40
    assert np.nanmax(np.hypot(*np.diff(ep.positions[:, 1], axis=0).T)) > 0
    assert sum(b.metadata["counts"]["policy_dli_calls"] for b in batch) == 4 * (ep.extra["dli_sample"].sum() - 5)


def test_a_sweep_of_different_points_in_one_batch(tmp_path):
    """Per-episode physics, PID and DLI settings, each in its own group: each episode is its single run."""
    exps = [_exp(duration=6.0),
            _exp(duration=6.0, physics={"magnet_gap": 0.018, "max_acceleration": 0.8}),
            _exp(duration=6.0, pid={"kp_v": 2.0, "ki_v": 1.0, "v_max": 0.2}),
            _exp(duration=6.0, dli={"always_current_pos": True, "var_coef": 0.0}),
            _exp(duration=6.0, dli={"rescue_history": "spliced", "rescue_after": 0})]
    seeds = [11, 12, 13, 14, 15]
    idx = list(range(len(exps)))
    batch = run_episodes(exps, idx, seeds, groups=idx)
    for i, (e, s) in enumerate(zip(exps, seeds)):
        single = run_closed_loop(e, i, s)
        _same(single, batch[i], f"sweep point {i}")


def test_an_unstable_episode_leaves_the_batch_and_the_others_go_on():
    """A divergence limit inside the tank stops the episodes that cross it, as it stops the single path."""
    exp = _exp(duration=6.0)
    seeds = [21, 22, 23]
    free = run_episodes(exp, [0, 1, 2], seeds, groups=[0, 1, 2])
    reach = [float(np.nanmax(np.hypot(ep.positions[:, :2, 0], ep.positions[:, :2, 1]))) for ep in free]
    limit = float(np.median(reach))  # one episode beyond it, one within it
    batch = run_episodes(exp, [0, 1, 2], seeds, diverge_radius=limit, groups=[0, 1, 2])
    single = []
    for i, s in enumerate(seeds):
        try:
            single.append(run_closed_loop(exp, i, s, diverge_radius=limit))
        except Exception as exc:  # noqa: BLE001
            single.append(exc)
    kinds = [type(r).__name__ for r in single]
    assert kinds == [type(r).__name__ for r in batch]
    assert "Unstable" in kinds and "Trajectories" in kinds, kinds
    for s, b in zip(single, batch):
        if isinstance(s, BaseException):
            assert str(s) == str(b)
        else:
            _same(s, b, "stable episode")


def test_bad_batches_are_refused():
    a, b = _exp(duration=6.0), _exp(duration=4.0)
    with pytest.raises(ValueError, match="duration"):
        run_episodes([a, b], [0, 1], [1, 2])
    with pytest.raises(ValueError, match="seeds"):
        run_episodes(a, [0, 1], [1])
    assert math.isfinite(run_episodes(a, [0], [3])[0].metadata["real_time_factor"])


def test_the_runner_with_the_batch_backend_writes_the_same_episode_files(tmp_path):
    """[execution] backend = "batch": blocks of whole lockstep groups stepped together, the same files as blocks of
    one lockstep group."""
    from lurebot_sim.runner.episodes import run_condition
    from lurebot_sim.runner.executors import SerialExecutor
    from lurebot_sim.trajectories import read_trajectories

    def exp(backend):
        raw = {"experiment": {"kind": "episodes", "name": "backend_check", "seed": 8},
               "condition": {"name": "dli_bp", "episodes": 5, "duration": 4.0, "lockstep": 2},
               "execution": {"workers": 1, "progress": False, "backend": backend, "batch_episodes": 3}}
        return validate(raw, source="<batch test>")

    files = {}
    for backend in ("single", "batch"):
        paths = run_condition(exp(backend), tmp_path / backend, executor=SerialExecutor(), progress=False,
                              log=lambda *a: None)
        files[backend] = [read_trajectories(p) for p in paths]
    assert len(files["single"]) == len(files["batch"]) == 5
    for i, (s, b) in enumerate(zip(files["single"], files["batch"])):
        assert b.metadata["lockstep"] == s.metadata["lockstep"]
        cs, cb = (dict(x.metadata.pop("config")) for x in (s, b))
        es, eb = cs["tables"].pop("execution"), cb["tables"].pop("execution")
        assert es["backend"] == "single" and eb["backend"] == "batch"
        assert cs == cb
        _same(s, b, f"episode file {i}")


def test_a_stopped_run_leaves_no_progress_note_nor_the_note_a_stopped_worker_was_writing(tmp_path, monkeypatch):
    """Whatever stops a run, its progress notes go, with the temporary file a worker stopped mid-write leaves
    (``closed_loop.note_files``): a run interrupted while one episode's note is whole and another's half-written
    keeps neither (it kept the second, and the Ctrl-C fault test saw it now and then)."""
    import pytest

    from lurebot_sim.runner import episodes
    from lurebot_sim.runner.closed_loop import _note, note_files
    from lurebot_sim.runner.config import validate
    from lurebot_sim.runner.executors import SerialExecutor

    exp = validate({"experiment": {"kind": "episodes", "name": "stop", "seed": 1},
                    "condition": {"name": "fish_pairs", "episodes": 2, "duration": 1.0}})
    tasks = [episodes.Task("fish_pairs", [0, 1], str(tmp_path), exp, 2.0)]

    def stopped(executor, fn, args, **kw):
        _note(episodes.progress_path(tmp_path, "fish_pairs", 0), 0.5)   # a whole note
        note_files(episodes.progress_path(tmp_path, "fish_pairs", 1))[1].write_text("0.")  # one cut mid-write
        raise KeyboardInterrupt

    monkeypatch.setattr(episodes, "run_all", stopped)
    with pytest.raises(KeyboardInterrupt):
        episodes.run_tasks(tasks, exp.execution, executor=SerialExecutor(), progress=False)
    assert not (tmp_path / ".progress").exists(), sorted(p.name for p in (tmp_path / ".progress").iterdir())
