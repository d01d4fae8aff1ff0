"""The main job: run the gap ladder ([0 real pairs ->] fish pairs -> DLI-SP -> DLI-ideal -> DLI-BP [-> DLI-BP-tracked]) and write the gap report.

The ladder's rungs are conditions of docs/facts.md, "Conditions"; the gaps are mean Hellinger
distances over the six distribution observables: model = H(ref, 3), physics = H(3, 4),
perception = H(4, 5), total = H(ref, 5) (H(ref, 4) when perception is not run), the
reference being condition 1 (virtual fish pairs) or, with real recordings given
(``reference=``), condition 0, real pairs (then also fish = H(0, 1), the virtual fish
against real ones). Every gap carries its bootstrap SE over episodes (NaN, with the reason,
when a side has fewer than 2 episodes), its size-matched permutation floor (mean, 95th
percentile, excess over the floor, p-value; ``lurebot_sim.analysis.compare``) and, beside
every distance to the reference, the split-half floor of the reference set (H between
random halves of its episodes). The report is the analysis room's ``write_report`` with
three extra sections from here: the ladder, the physics diagnostics of the twin's
episodes, and their figures.
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lurebot_sim import analysis
from lurebot_sim.analysis import floors
from lurebot_sim.runner.conditions import CONDITIONS
from lurebot_sim.runner.config import Experiment, validate
from lurebot_sim.runner.episodes import check_size, check_weights, plan_tasks, run_tasks
from lurebot_sim.cliflags import writable_dir
from lurebot_sim.runner import manifest
from lurebot_sim.runner.executors import make_executor
from lurebot_sim.runner.manifest import ManifestMismatch
from lurebot_sim.trajectories import read_folder

#: The key and label of the real recordings when they are the reference (condition 0): pairs, or groups.
REAL = "real_pairs"
REAL_LABEL = "0 real pairs"
REAL_GROUPS = "real_groups"
REAL_GROUPS_LABEL = "0 real groups"
REALS = {REAL: REAL_LABEL, REAL_GROUPS: REAL_GROUPS_LABEL}

#: Why the group ladder has no tracked rung (it ends at DLI-BP in a group).
NO_TRACKED_GROUP = ("not run: the tracker in the loop (lurebot_sim.perception.pipeline.TrackedObserver) reports one "
                    "lure and one fish (its tracked poses 0 and 1), so a lure among several fish cannot be seen "
                    "through the rendered cameras; the group ladder ends at 4 DLI-BP in a group, and its total gap "
                    "is H(reference, 4)")

#: What ``--quick`` says in its printout, ``gap.json`` and the report's header.
SMOKE_TEST = "smoke test: sizes too small to resolve any rung"

#: Random splits of the reference set for its split-half floor.
N_SPLITS = 200


def _label(name: str) -> str:
    return REALS[name] if name in REALS else CONDITIONS[name].label


def _real_key(names) -> str | None:
    """The real reference among ``names`` (:data:`REAL` or :data:`REAL_GROUPS`), or None."""
    return next((k for k in REALS if k in names), None)


def is_group_ladder(conditions: Sequence[str]) -> bool:
    """Whether ``conditions`` are rungs of the group ladder (``CONDITIONS.ladder(groups=True)``); a list that
    mixes the two ladders is refused (ValueError naming the conditions of each)."""
    group = [c for c in conditions if c in CONDITIONS.ladder(groups=True)]
    pair = [c for c in conditions if c not in group]
    if group and pair:
        raise ValueError(f"[gap] conditions mixes the pair ladder {pair} and the group ladder {group}: a ladder is "
                         "one or the other")
    return bool(group)


#: The built-in ladder, identical to experiments/gap.toml (a test keeps them equal), so that
#: ``lurebot-sim gap`` works from an installed package without the repository's files. The sizes
#: are docs/analysis.md's "Sizes for the gap ladder": ``floors.ladder_sizes(0.05, perception_h=0.10)``
#: (23 × 600 s, 9 × 300 s tracked) rounded up, so that the model and physics rungs resolve
#: H = 0.05 and the perception and total rungs 0.10 (predicted p95 floors 0.023–0.024 and 0.046–0.047).
DEFAULT_GAP: dict[str, Any] = {
    "experiment": {"kind": "gap", "name": "gap", "seed": 2024},
    "gap": {
        "conditions": ["fish_pairs", "dli_sp", "dli_ideal", "dli_bp", "dli_bp_tracked"],
        "episodes": 24, "duration": 600.0, "tracked_episodes": 10, "tracked_duration": 300.0, "bootstrap": 300,
        "quick": {"episodes": 4, "duration": 90.0, "tracked_episodes": 1, "tracked_duration": 15.0, "bootstrap": 100},
    },
    "dli": {"var_coef": 1.0, "always_current_pos": False},
}

#: The built-in group ladder, identical to experiments/gap_groups.toml (a test keeps them equal): the 2019 ring
#: corridor's zebrafish groups. ``lurebot-sim gap --reference`` with group trials runs it. ``[gap] agents``: the
#: individuals of a group episode (0: the reference's; 6 without one); the lure rungs hold one lure and
#: ``agents − 1`` fish. Sizes: 8 × 600 s (80 simulated minutes per condition, beside the real fish_only set's
#: 1.86 h of complete groups), ``--quick`` 2 × 60 s; the tracked sizes are unused (the ladder has no tracked rung).
DEFAULT_GAP_GROUPS: dict[str, Any] = {
    "experiment": {"kind": "gap", "name": "gap_groups", "seed": 2019},
    "gap": {
        "conditions": ["fish_groups", "dli_ideal_groups", "dli_bp_groups"], "agents": 0,
        "episodes": 8, "duration": 600.0, "tracked_episodes": 1, "tracked_duration": 60.0, "bootstrap": 300,
        "quick": {"episodes": 2, "duration": 60.0, "bootstrap": 50},
    },
    "twin": {"preset": "plos2019"},
    "fish": {"preset": "zebrafish_groups"},
    "dli": {"weights": "dli_groups_pair", "selection": "closest", "var_coef": 1.0, "always_current_pos": False},
}

#: The individuals of a group episode when neither ``[gap] agents`` nor a reference says (the 2019 trials' six).
GROUP_AGENTS = 6

#: CPU seconds per simulated second of each rung's condition (:attr:`Condition.cpu_cost`), for the wall
#: time predicted before a run.
CPU_COST = {name: CONDITIONS[name].cpu_cost for name in CONDITIONS.rungs()}


def gap_rungs(present: Sequence[str], reference: str | None = None) -> list[tuple[str, str, str]]:
    """(name, lower, upper) of each gap computable from the conditions ``present``, by their rungs.

    ``reference`` is condition 0 (:data:`REAL` or :data:`REAL_GROUPS`) or rung 1 (``fish_pairs``, or
    ``fish_groups`` in the group ladder; default: the real one when present, else rung 1): the model and total
    rungs are measured from it; with real recordings as the reference, ``fish`` = H(0, 1) is added.
    """
    present = list(present)
    groups = is_group_ladder([n for n in present if n not in REALS])
    at = {CONDITIONS[n].rung: n for n in CONDITIONS.ladder(groups=groups)}
    reference = reference or _real_key(present) or at[1]
    # without perception: what the twin adds up to; the error model (rung 6) stands in for the renders (rung 5)
    # when they are absent
    top = next((at[r] for r in (5, 6) if at.get(r) in present), at[4])
    rungs = []
    if reference in REALS:
        rungs.append(("fish", reference, at[1]))
    rungs += [("model", reference, at[3]), ("physics", at[3], at[4]),
              ("perception", at[4], at.get(5)), ("perception_modelled", at[4], at.get(6)),
              ("error_model", at.get(5), at.get(6)), ("total", reference, top)]
    return [r for r in rungs if r[1] in present and r[2] in present]


#: (name, lower rung, upper rung) of each gap with the virtual fish as the reference.
GAPS = tuple(gap_rungs(CONDITIONS.ladder()))


def default_gap_experiment(groups: bool = False) -> Experiment:
    """The built-in ladder of pairs (:data:`DEFAULT_GAP`) or of groups (:data:`DEFAULT_GAP_GROUPS`)."""
    if groups:
        return validate(copy.deepcopy(DEFAULT_GAP_GROUPS), source="<built-in group gap ladder>",
                        default_name="gap_groups")
    return validate(copy.deepcopy(DEFAULT_GAP), source="<built-in gap ladder>", default_name="gap")


def group_size(exp: Experiment, reference: list | None = None) -> int:
    """The individuals N of a group episode of the group ladder ``exp``: ``[gap] agents``, else the reference's,
    else :data:`GROUP_AGENTS`. A reference whose episodes do not all hold N analysed individuals, or an
    ``[gap] agents`` that is not the reference's, is refused (ValueError naming both)."""
    given = exp.gap.agents
    if reference:
        sizes = sorted({len(ep.analysed_agents()) for ep in reference})
        if len(sizes) != 1:
            raise ValueError(f"the reference's episodes hold groups of different sizes {sizes}: the group ladder "
                             "compares groups of one size")
        if given and given != sizes[0]:
            raise ValueError(f"[gap] agents = {given}: the reference's groups hold {sizes[0]} individuals "
                             f"(set agents = {sizes[0]} or 0, the reference's)")
        n = sizes[0]
    else:
        n = given or GROUP_AGENTS
    if n < 3:
        raise ValueError(f"[gap] agents = {n}: a group ladder needs groups of at least 3 individuals "
                         "(pairs have their own ladder, experiments/gap.toml)")
    return n


def group_arena(exp: Experiment, reference: list | None = None):
    """The walls of the group ladder ``exp``: its one arena (:func:`~lurebot_sim.runner.conditions.group_walls`:
    ``[fish]``, ``[dli] weights`` and ``[twin]`` alike), which every reference episode's recorded walls must be
    (ValueError naming the one that differs)."""
    from lurebot_sim.runner.conditions import group_walls, same_walls

    walls = group_walls(exp)
    for ep in reference or []:
        if not same_walls(ep.walls, walls):
            raise ValueError(f"the reference ({ep.metadata.get('trial') or ep.metadata.get('source', '?')}): its "
                             f"arena {ep.walls} is not the ladder's {walls} ([fish], [dli] weights, [twin])")
    return walls


def gap_sizes(exp: Experiment, quick: bool = False) -> dict[str, Any]:
    """The ``[gap]`` table in force (``[gap.quick]`` over it with ``quick``)."""
    return {**exp.gap.to_table(), **(exp.gap_quick if quick else {})}


def sizes_to_resolve(h: float, perception_h: float | None = None, *, duration: float = 600.0,
                     tracked_duration: float = 300.0) -> dict[str, Any]:
    """The ``[gap]`` sizes whose predicted p95 floors are at most h/2 on the model and physics rungs and
    perception_h/2 (default h/2) on the perception and total rungs (:func:`lurebot_sim.analysis.floors.ladder_sizes`)."""
    return floors.ladder_sizes(h, perception_h=perception_h, duration=duration, tracked_duration=tracked_duration)


def predicted_cost(g: dict[str, Any], workers: int | None = None) -> dict[str, Any]:
    """CPU seconds per condition of the sizes ``g`` at :data:`CPU_COST`, and the wall time on ``workers`` cores."""
    workers = workers or os.cpu_count() or 1
    names = [n for n in g.get("conditions", CONDITIONS.ladder()) if n in CPU_COST]
    cpu = floors.ladder_cpu_seconds(g, CPU_COST, conditions=names)
    total = sum(cpu.values())
    return {"cpu_seconds": cpu, "cpu_total": total, "workers": workers, "wall_seconds": total / workers}


def describe_sizes(g: dict[str, Any], workers: int | None = None) -> str:
    """The sizes, the predicted floors of each rung and the predicted wall time, in a few lines."""
    c = predicted_cost(g, workers)
    side = {n: (g["tracked_episodes"] * g["tracked_duration"] if "rendered" in CONDITIONS[n].tags
                else g["episodes"] * g["duration"]) for n in g["conditions"]}
    tracked = any("rendered" in CONDITIONS[n].tags for n in g["conditions"])
    lines = [f"sizes: {g['episodes']} × {g['duration']:g} s per condition"
             + (f", {g['tracked_episodes']} × {g['tracked_duration']:g} s tracked" if tracked else "")]
    pf = []
    for name, a, b in gap_rungs(g["conditions"]):
        if a not in floors.FLOOR_COEF or b not in floors.FLOOR_COEF:
            continue
        p95 = floors.floor_p95(side[a], side[b], floors.FLOOR_COEF[a], floors.FLOOR_COEF[b])
        pf.append(f"{name} {p95:.3f} (resolves ≳ {2 * p95:.3f})")
    if pf:
        lines.append("predicted p95 floors (virtual fish and DLI coefficients, docs/analysis.md): " + ", ".join(pf))
    elif is_group_ladder(g["conditions"]):
        lines.append("no predicted floors: the group conditions' floor coefficients are not measured; each rung's "
                     "own permutation floor (in the report) says what it resolves")
    lines.append(f"predicted cost: {c['cpu_total']:.0f} CPU-s, about {c['wall_seconds'] / 60:.1f} min wall on "
                 f"{c['workers']} cores (costs measured on a quiet 2-core machine; a shared one takes longer)")
    return "\n".join(lines)


def ladder_experiments(exp: Experiment, quick: bool = False, agents: int | None = None) -> dict[str, Experiment]:
    """One episodes-experiment per rung, sized by ``[gap]`` (or ``[gap.quick]``); rendered rungs use the tracked sizes.

    In the group ladder every episode holds ``agents`` individuals (default :func:`group_size` of ``exp``):
    fish groups ``agents`` fish, the lure rungs one lure and ``agents − 1`` fish (``[condition] fish``)."""
    g = gap_sizes(exp, quick)
    groups = is_group_ladder(g["conditions"])
    if groups:
        agents = agents or group_size(exp)
    out = {}
    for name in g["conditions"]:
        tracked = "rendered" in CONDITIONS[name].tags
        o = {"experiment.name": f"{exp.name}_{name}", "experiment.seed": exp.seed * 10 + CONDITIONS[name].rung,
             "experiment.description": "", "experiment.out": None, "condition.name": name,
             "condition.episodes": g["tracked_episodes"] if tracked else g["episodes"],
             "condition.duration": g["tracked_duration"] if tracked else g["duration"]}
        if groups:
            o["condition.fish"] = agents if name == "fish_groups" else agents - 1
        out[name] = exp.with_overrides(o, kind="episodes")
    return out


# --------------------------------------------------------------------------- the real reference


def read_reference(paths, *, fps: float | None = None, scale: float | None = None, preprocess: str = "auto",
                   log=print, **settings) -> tuple[list, dict[str, Any]]:
    """Real recordings (files or folders, any format ``lurebot_sim.read_trajectories`` reads) as the
    reference condition: read, all-NaN episodes left out (counted), preprocessed (``preprocess``: auto =
    the raw tracker formats, on, off; ``settings``: fields of ``PreprocessParams``, e.g. ``body_length``).

    Returns the episodes and a record of what was read (paths, episodes, seconds, options, each
    episode's preprocessing counts). Raises ``ValueError`` naming a missing path or an unreadable file.
    """
    from lurebot_sim.trajectories.recordings import load_recordings

    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    given = {k: v for k, v in (("fps", fps), ("scale", scale)) if v is not None}
    clean, info = load_recordings(paths, options=given, preprocess=preprocess, settings=settings,
                                  what="reference", strict=True, log=log, warn=log)
    log(f"reference: {len(clean)} real episodes, {info['usable_seconds'] / 3600:.2f} h usable, "
        f"from {', '.join(map(str, paths))}")
    return clean, info


def observe_conditions(episodes: dict[str, list], log=print) -> dict[str, dict]:
    """Every simulated condition of ``episodes`` observed as the real reference was, in place; their counts.

    The reference's recordings lost their still fish, the partner's samples and the short
    runs in preprocessing; a simulated condition compared with them loses the same ones
    (:func:`lurebot_sim.trajectories.observe.observe_like`, the robot left out), or the
    distance would weigh what the recordings cannot show.
    """
    from lurebot_sim.trajectories.observe import observe_like

    key = _real_key(episodes)
    real = episodes[key]
    counts = {}
    for name in [n for n in episodes if n != key]:
        episodes[name], c = observe_like(episodes[name], real)
        counts[name] = c
        removed, share = _removed(c)
        log(f"observed as the recordings: {name}: {removed} of {c['observed_agent_samples']} agent samples removed "
            f"({share:.1f} %: still {c['observed_still_removed']}, partner "
            f"{c['observed_partner_removed']}, short runs {c['observed_short_segment_removed']})")
    return counts


def _removed(c: dict) -> tuple[int, float]:
    """The agent-samples an observation removed (counts of ``observe_like``) and their share of those seen, %."""
    removed = c["observed_still_removed"] + c["observed_partner_removed"] + c["observed_short_segment_removed"]
    return removed, 100.0 * removed / max(1, c["observed_agent_samples"])


# --------------------------------------------------------------------------- the job


def run_gap(exp: Experiment | None = None, out_dir: str | Path = "gap-report", quick: bool = False,
            executor=None, log=print, fresh: bool = False, reference=None, reference_options: dict | None = None,
            n_perm: int = analysis.N_PERM) -> dict[str, Any]:
    """Run the ladder into ``out_dir/episodes/<condition>/`` and write the report into ``out_dir``.

    ``reference``: real recordings (a path or a list of files and folders, :func:`read_reference`
    with ``reference_options``) as condition 0; without it the virtual fish pairs are the reference.
    ``n_perm``: random partitions of every gap's permutation floor.

    Returns the summary written to ``out_dir/gap.json`` (gaps with errors and floors,
    physics diagnostics, timings, which rungs ran). Every rung's folder is
    checked against its manifest before any work: episodes of other sizes or
    settings (``--quick`` ones under a full run) are refused
    (:class:`~lurebot_sim.runner.manifest.ManifestMismatch`, every rung's
    differences listed) unless ``fresh``, which deletes them.
    """
    t_start = time.perf_counter()
    real, real_info = None, None
    if reference is not None:
        real, real_info = read_reference(reference, log=log, **(reference_options or {}))
    exp = _ladder_for(exp, real, log)
    groups = is_group_ladder(exp.gap.conditions)
    agents = None
    if groups:
        agents = group_size(exp, real)
        group_arena(exp, real)
        log(f"group ladder: {agents} individuals per episode (the lure rungs: 1 lure and {agents - 1} fish), "
            f"arena {exp.fish.walls_m}")
    rungs = ladder_experiments(exp, quick, agents=agents)
    check_size(list(rungs.values()), out_dir, f"{exp.source}: the gap ladder")
    out_dir = writable_dir(out_dir)
    skipped: dict[str, str] = {"dli_bp_tracked": NO_TRACKED_GROUP} if groups else {}
    g = gap_sizes(exp, quick)
    if quick:
        log(SMOKE_TEST)
    if any(CONDITIONS[n].dli for n in rungs):
        check_weights(exp.dli.weights)
    # All rungs' tasks go to one pool at once, longest first (by each condition's cost), so both cores stay busy.
    tasks, refused = [], []
    for name, rexp in rungs.items():
        try:
            tasks += plan_tasks(rexp, out_dir / "episodes" / name, fresh=fresh, log=log)
        except ManifestMismatch as exc:
            refused.append(str(exc))
    if refused:
        raise ManifestMismatch("\n".join(refused))
    manifest.write(out_dir, "gap", manifest.settings_of(exp.seed, {"gap": g}, {
        "quick": quick, "reference": real_info["paths"] if real_info else None}), exp.seed,
        manifest.read(out_dir), conditions={n: manifest.digest(manifest.condition_settings(r))
                                            for n, r in rungs.items()})
    total = sum(t.seconds for t in tasks)
    ex = exp.execution
    own = executor is None
    timings: dict[str, float] = {}
    if tasks:
        if own:
            executor = make_executor(ex.executor, ex.address, ex.workers)
        log(describe_sizes(g, ex.workers or None))
        log(f"gap ladder: {len(rungs)} conditions, {total / 60:.1f} simulated minutes to run on {executor.describe()}")

        def done(task, res):
            timings[task.condition] = timings.get(task.condition, 0.0) + sum(r["wall_s"] for r in res)

        try:
            run_tasks(tasks, ex, executor, desc="gap ladder", longest_first=True, on_done=done)
        finally:
            if own:
                executor.close()
    t_sim = time.perf_counter() - t_start

    episodes = {}
    if real is not None:
        episodes[REAL_GROUPS if groups else REAL] = real
    episodes.update({name: read_folder(out_dir / "episodes" / name) for name in rungs})
    recorded = dict(episodes)
    observation = observe_conditions(episodes, log=log) if real is not None else {}
    summary = write_gap_report(episodes, out_dir, n_boot=g["bootstrap"], seed=exp.seed, skipped=skipped, log=log,
                               quick=quick, n_perm=n_perm, reference_info=real_info, recorded=recorded,
                               observation=observation)
    if observation:
        summary["observation"] = observation
    if groups:
        summary["agents"] = agents
    summary.update({"quick": quick, "config": exp.to_dict(), "sizes": g,
                    "predicted": predicted_cost(g, ex.workers or None),
                    "wall_seconds": {"simulation": t_sim, "total": time.perf_counter() - t_start,
                                     "task_seconds_per_condition": timings}})
    (out_dir / "gap.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    log(format_summary(summary))
    log(f"report: {out_dir / 'report.md'}")
    return summary


def _ladder_for(exp: Experiment | None, real: list | None, log=print) -> Experiment:
    """The ladder to run: ``exp``, or without one the built-in ladder that fits the reference (groups of three or
    more individuals: the group ladder). A reference of groups given to a pair ladder, or of pairs to a group
    ladder, is refused (ValueError naming its group size and the ladder's conditions)."""
    n = sorted({len(ep.analysed_agents()) for ep in real}) if real else []
    if exp is None:
        exp = default_gap_experiment(groups=bool(n) and max(n) >= 3)
        if n and max(n) >= 3:
            log(f"the reference holds groups ({'/'.join(map(str, n))} individuals): the group ladder "
                "(the same as experiments/gap_groups.toml)")
    groups = is_group_ladder(exp.gap.conditions)
    if n and (max(n) >= 3) != groups:
        raise ValueError(f"{exp.source}: the reference's episodes hold {'/'.join(map(str, n))} individuals, but "
                         f"[gap] conditions {list(exp.gap.conditions)} are the {'group' if groups else 'pair'} "
                         f"ladder (use experiments/{'gap' if groups else 'gap_groups'}.toml, or no --config)")
    return exp


def _observation_text(observation: dict | None) -> str:
    """Per condition, the share of agent samples the observation removed."""
    if not observation:
        return "nothing removed"
    return "; ".join(f"{_label(name)} {_removed(c)[1]:.1f} % removed" for name, c in observation.items())


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# --------------------------------------------------------------------------- the report


def ladder_observables(names) -> tuple[str, ...]:
    """The observables of a ladder over the conditions ``names``: the pair's six, or in the group ladder the six
    (over every pair of the group) and the nine group observables (docs/analysis.md, "Group observables")."""
    from lurebot_sim.analysis.observables import GROUP_KEYS, PAIR_KEYS

    groups = is_group_ladder([n for n in names if n not in REALS]) or REAL_GROUPS in names
    return PAIR_KEYS + GROUP_KEYS if groups else PAIR_KEYS


def ladder(episodes: dict[str, list], n_boot: int, seed: int, n_perm: int = analysis.N_PERM,
           reference: str | None = None, splits: dict | None = None,
           recorded: dict[str, list] | None = None) -> list[dict[str, Any]]:
    """The gaps that can be computed from the rungs present, each with its SE, floor and p-value.

    ``recorded``: the simulated conditions as recorded when ``episodes`` holds them observed as
    the real reference was (:func:`observe_conditions`): a rung to the real pairs compares the
    observed episodes, a rung between two simulated conditions (physics, perception) the
    recorded ones, so that it measures what the twin does, stalls included.

    Row keys: ``gap``, ``a``, ``b``, ``H``, ``H_se`` (NaN when a side has < 2 episodes:
    ``se_note`` says why), ``floor_mean``, ``floor_p95``, ``excess``, ``p_value``,
    ``resolved``, ``verdict`` (in words), the same per observable (``per_observable``,
    ``per_observable_se``, ``per_observable_floor_p95``, ``per_observable_p``),
    ``n_episodes``, ``seconds``, ``floor_note`` and, for a distance to the reference,
    ``split_half`` (the reference's split-half floor: mean, SD, splits, episodes).
    """
    an = analysis
    rng = np.random.default_rng([seed, 0x6A9])
    keys = ladder_observables(list(episodes))
    rows = []
    for name, a, b in gap_rungs(list(episodes), reference):
        src = episodes if recorded is None or a in REALS or b in REALS else recorded
        c = an.compare(src[a], src[b], n_boot=n_boot, n_perm=n_perm, seed=rng,
                       label_a=_label(a), label_b=_label(b), observables=keys)
        f = c.floor
        row = {"gap": name, "a": a, "b": b, "H": c.mean, "H_se": c.mean_se, "se_note": c.se_note,
               "floor_mean": c.floor_mean(), "floor_p95": c.floor_p95(), "excess": c.excess(),
               "p_value": c.p_value(), "resolved": c.resolved(), "verdict": c.verdict(),
               "per_observable": {k: c.h[k] for k in c.keys}, "per_observable_se": {k: c.se[k] for k in c.keys},
               "per_observable_floor_mean": {k: c.floor_mean(k) for k in c.keys},
               "per_observable_floor_p95": {k: c.floor_p95(k) for k in c.keys},
               "per_observable_p": {k: c.p_value(k) for k in c.keys},
               "n_episodes": list(c.n_episodes), "seconds": list(c.durations),
               "n_perm": f.n_perm if f else 0, "floor_unit_s": f.unit_s if f else math.nan,
               "floor_note": f.note if f else "no floor"}
        if splits and a in splits:
            row["split_half"] = splits[a]
        rows.append(row)
    return rows


def reference_split_half(episodes: dict[str, list], reference: str, seed: int, n_splits: int = N_SPLITS) -> dict:
    """The split-half floor of the reference (H between random halves of its episodes), or {} with < 2 episodes."""
    eps = episodes.get(reference)
    if not eps or len(eps) < 2:
        return {}
    s = analysis.split_half(eps, n_splits=n_splits, seed=seed, label=_label(reference),
                            observables=ladder_observables(list(episodes)))
    return {reference: {"mean": s.mean, "sd": s.mean_sd, "n_splits": s.n_splits, "n_episodes": s.n_episodes,
                        "per_observable": {k: v for k, v in s.h.items() if math.isfinite(v)}}}


def physics_diagnostics(episodes: dict[str, list]) -> dict[str, dict[str, Any]]:
    """Per physics condition: mean and SE over episodes of every diagnostic, and count totals."""
    from lurebot_sim.runner.scores import episode_diagnostics, point_scores

    out = {}
    for name in CONDITIONS.twin():
        eps = episodes.get(name)
        if not eps:
            continue
        per = [episode_diagnostics(ep) for ep in eps]
        keys = [k for k in per[0] if k != "minutes"]
        stats = {}
        for k in keys:
            v = np.array([p[k] for p in per], dtype=float)
            se = float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan
            stats[k] = {"mean": float(np.nanmean(v)), "se": se}
        totals: dict[str, int] = {}
        for ep in eps:
            for k, v in ep.metadata.get("counts", {}).items():
                if isinstance(v, (int, float)):
                    totals[k] = totals.get(k, 0) + int(v)
        pooled = point_scores(eps)
        rtf = [ep.metadata.get("real_time_factor") for ep in eps if ep.metadata.get("real_time_factor")]
        out[name] = {"per_episode": stats, "pooled": pooled, "counts": totals,
                     "real_time_factor_median": float(np.median(rtf)) if rtf else None,
                     "n_episodes": len(eps), "minutes": sum(p["minutes"] for p in per)}
    return out


def _fmt(h, se):
    return f"{h:.3f} ± {se:.3f}" if math.isfinite(se) else f"{h:.3f}"


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "–"
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def _f3(x: float) -> str:
    return f"{x:.3f}" if math.isfinite(x) else "–"


def _words(r: dict) -> str:
    """Whether a gap is told apart from its size-matched floor, in words."""
    if r["resolved"] is None:
        return "no floor computed: cannot be told from sampling noise"
    if r["resolved"]:
        return "resolved (beyond its floor)"
    return "within its floor: not distinguishable from zero at these sizes"


def _split_words(r: dict) -> str:
    s = r.get("split_half")
    if not s:
        return ""
    rel = ("above it (by more than 2 SD)" if r["H"] > s["mean"] + 2 * s["sd"]
           else "within 2 SD of it: no further from the reference than two halves of the reference are")
    return (f"split-half floor of {_label(r['a'])} {s['mean']:.3f} ± {s['sd']:.3f} (SD over {s['n_splits']} random "
            f"halves of {s['n_episodes']} episodes): H is {rel}")


def gap_section(rows, skipped, splits=None, quick: bool = False) -> str:
    has_split = any(r.get("split_half") for r in rows)
    n_obs = len(rows[0]["per_observable"]) if rows else 6
    what = ("six distribution observables" if n_obs == 6 else
            f"{n_obs} distribution observables (the pair's six over every pair of a group and the group's nine)")
    lines = []
    if quick:
        lines += [f"**{SMOKE_TEST[0].upper() + SMOKE_TEST[1:]}.** `--quick` checks that every rung runs; its "
                  "floors (below) are too high for any figure here to be a result.", ""]
    lines += [f"Mean Hellinger distance over the {what} (0 identical, 1 disjoint; "
              "≲0.1 good, 0.1–0.2 fair, ≳0.2 dissimilar) ± bootstrap SE over episodes (none where a side has "
              "fewer than 2 episodes). Floor: H between two sets of exactly the two sides' sizes drawn from one "
              "condition (a permutation of episode units, docs/analysis.md \"Floors\"): its mean and 95th "
              "percentile, the excess H − floor mean and the permutation p-value; a gap is resolved when p < 0.05."
              + (" Split-half: H between random halves of the reference's episodes (how far two sets of the "
                 "reference itself fall apart), beside every distance to it." if has_split else ""), "",
              "| gap | compared | H ± SE | floor mean | floor p95 | excess | p | " + ("split-half of the reference | "
                                                                                 if has_split else "") + "verdict |",
              "|---|---|---|---|---|---|---|" + ("---|" if has_split else "") + "---|"]
    for r in rows:
        s = r.get("split_half")
        cell = (f"{s['mean']:.3f} ± {s['sd']:.3f} | " if s else "– | ") if has_split else ""
        lines.append(f"| {r['gap']} | {_label(r['a'])} vs {_label(r['b'])} | {_fmt(r['H'], r['H_se'])} | "
                     f"{_f3(r['floor_mean'])} | {_f3(r['floor_p95'])} | {_f3(r['excess'])} | {_p(r['p_value'])} | "
                     f"{cell}{_words(r)} |")
    notes = []
    for r in rows:
        if r["se_note"] and not math.isfinite(r["H_se"]):
            notes.append(f"{r['gap']}: {r['se_note']}.")
        if r["floor_note"]:
            notes.append(f"{r['gap']}: floor {r['floor_note']}.")
        sw = _split_words(r)
        if sw:
            notes.append(f"{r['gap']}: {sw}.")
    if notes:
        lines += [""] + [f"- {n}" for n in notes]
    if splits and not has_split:
        lines += ["", "Split-half H of " + ", ".join(f"{_label(k)} {v['mean']:.3f} ± {v['sd']:.3f}"
                                                      for k, v in splits.items()) + "."]
    if rows:
        obs = list(rows[0]["per_observable"])
        lines += ["", "Per observable: H ± SE [floor p95; p]:", "",
                  "| gap | " + " | ".join(obs) + " |", "|---|" + "---|" * len(obs)]
        for r in rows:
            lines.append(f"| {r['gap']} | " + " | ".join(
                (f"{_fmt(r['per_observable'][k], r['per_observable_se'][k])} "
                 f"[{_f3(r['per_observable_floor_p95'][k])}; {_p(r['per_observable_p'][k])}]")
                if k in r["per_observable"] else "–" for k in obs) + " |")
    for name, why in skipped.items():
        lines += ["", f"{_label(name)}: {why}. The perception gap is not measured in this report."]
    return "\n".join(lines) + "\n"


_DIAG_ROWS = [
    ("lure_error_cm", "lure tracking error (lure–goal distance), mean (cm)"),
    ("lure_error_median_cm", "lure tracking error, median (cm)"),
    ("lure_error_p95_cm", "lure tracking error, 95th percentile (cm)"),
    ("lure_robot_offset_cm", "lure–magnet offset, mean (cm)"),
    ("coupled_fraction", "fraction of time coupled"),
    ("slip_rate_per_min", "slips per minute"),
    ("slips", "slips per episode"),
    ("recaptures", "re-captures per episode"),
    ("rejected_dli_samples", "rejected DLI draws per episode"),
    ("pid_saturations", "PID saturated cycles per episode"),
    ("lure_jerk_rms", "lure RMS jerk (m/s³)"),
]


def diagnostics_section(diag) -> str:
    if not diag:
        return "No physics-in-the-loop condition ran.\n"
    names = list(diag)
    lines = ["From the twin's episodes (ground truth at 30 Hz): mean over episodes ± SE.", "",
             "| | " + " | ".join(_label(n) for n in names) + " |", "|---|" + "---|" * len(names)]
    for key, label in _DIAG_ROWS:
        cells = []
        for n in names:
            s = diag[n]["per_episode"].get(key)
            cells.append(_fmt(s["mean"], s["se"]) if s else "–")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("| simulated minutes | " + " | ".join(f"{diag[n]['minutes']:.1f}" for n in names) + " |")
    lines.append("| real-time factor (median, one core) | " + " | ".join(
        f"{diag[n]['real_time_factor_median']:.0f}×" if diag[n]["real_time_factor_median"] else "–" for n in names) + " |")
    lines += ["", "Counts over all episodes (every fallback, clip and event the twin, the controller and the fish recorded):", ""]
    keys = sorted(set().union(*(diag[n]["counts"] for n in names)))
    lines += ["| count | " + " | ".join(_label(n) for n in names) + " |", "|---|" + "---|" * len(names)]
    for k in keys:
        lines.append(f"| {k} | " + " | ".join(str(diag[n]["counts"].get(k, 0)) for n in names) + " |")
    return "\n".join(lines) + "\n"


def csv_rows(rows, quick: bool = False) -> list[dict[str, Any]]:
    """The ladder as CSV rows: one per gap and observable and one per gap for the mean, floors and p-values included."""
    out = []
    for r in rows:
        s = r.get("split_half") or {}
        obs = [(k, r["per_observable"][k], r["per_observable_se"][k], r["per_observable_floor_mean"][k],
                r["per_observable_floor_p95"][k], r["per_observable_p"][k], s.get("per_observable", {}).get(k, math.nan))
               for k in r["per_observable"]]
        obs.append(("mean", r["H"], r["H_se"], r["floor_mean"], r["floor_p95"], r["p_value"], s.get("mean", math.nan)))
        for k, h, se, fm, fp, p, sh in obs:
            out.append({"gap": r["gap"], "a": r["a"], "b": r["b"], "observable": k, "H": h, "H_se": se,
                        "floor_mean": fm, "floor_p95": fp, "excess": h - fm, "p_value": p,
                        "resolved": (None if not math.isfinite(p) else bool(p < analysis.ALPHA)),
                        "split_half_mean": sh, "split_half_sd": s.get("sd", math.nan) if k == "mean" else math.nan,
                        "n_episodes_a": r["n_episodes"][0], "n_episodes_b": r["n_episodes"][1],
                        "seconds_a": r["seconds"][0], "seconds_b": r["seconds"][1], "n_perm": r["n_perm"],
                        "smoke_test": quick,
                        "note": "; ".join(n for n in (r["se_note"] if not math.isfinite(se) else "", r["floor_note"]) if n)})
    return out


def write_gap_report(episodes: dict[str, list], out_dir: Path, n_boot: int = 200, seed: int = 0,
                     skipped: dict[str, str] | None = None, log=print, quick: bool = False,
                     n_perm: int = analysis.N_PERM, reference_info: dict | None = None,
                     recorded: dict[str, list] | None = None, observation: dict | None = None) -> dict[str, Any]:
    """Gap ladder (with floors) + physics diagnostics + figures, inside the analysis room's report.

    The reference is :data:`REAL` when ``episodes`` holds it, else the virtual fish pairs.
    ``recorded``: the simulated episodes as recorded, when ``episodes`` holds them observed as
    the recordings were (``observation``: the counts of :func:`observe_conditions`); the
    physics diagnostics read their per-step records.
    """
    from lurebot_sim.runner.plots import plot_gap_ladder, plot_physics_diagnostics

    skipped = dict(skipped or {})
    out_dir = Path(out_dir)
    an = analysis
    groups = REAL_GROUPS in episodes or is_group_ladder([n for n in episodes if n not in REALS])
    reference = _real_key(episodes) or ("fish_groups" if groups else "fish_pairs")
    real = reference in REALS
    splits = reference_split_half(episodes, reference, seed)
    rows = ladder(episodes, n_boot, seed, n_perm=n_perm, reference=reference, splits=splits, recorded=recorded)
    recorded = recorded if recorded is not None else episodes
    diag = physics_diagnostics(recorded)
    plot_gap_ladder(rows, out_dir / "gap_ladder.png", splits, title=SMOKE_TEST if quick else None)
    if diag:
        plot_physics_diagnostics(recorded, out_dir / "physics_diagnostics.png")
    an.write_csv(out_dir / "gap_ladder.csv", csv_rows(rows, quick))
    from lurebot_sim.analysis.report import Section

    models = perception_models(recorded)
    sections = [
        Section(title="The gap ladder", text=gap_section(rows, skipped, splits, quick) + "".join(
                    f"\n\n{_label(n)}: {why}." for n, why in models.items()), where="start",
                figures=[("Gap ladder: mean H with bootstrap SE, its size-matched floor (mean and p95) and the "
                          "reference's split-half floor (left), per observable with floor p95 (right)",
                          out_dir / "gap_ladder.png")]),
        Section(title="Physics diagnostics", text=diagnostics_section(diag), where="start",
                figures=[("Lure tracking error and lure-magnet offset in the twin", out_dir / "physics_diagnostics.png")]
                if diag else []),
    ]
    conditions = {_label(k): v for k, v in episodes.items()}
    unit = "groups" if groups else "pairs"
    ref_text = (f"The reference condition is 0, real {unit} (" + ", ".join(reference_info["paths"]) + f"; "
                f"{reference_info['episodes']} recordings, {reference_info['usable_seconds'] / 3600:.2f} h usable after "
                "preprocessing): the model and total rungs are measured from it, and fish = H(0, 1) is the virtual "
                f"fish against real ones. For every distance to the real {unit} (those rungs and the report's tables) "
                "the simulated conditions are observed as the recordings were (their preprocessing's stillness "
                "test, partner rule and shortest run, identities kept, the robot left out: "
                + _observation_text(observation) + "); the physics and perception rungs compare the twin's "
                "conditions as recorded." if real and reference_info else
                f"The reference condition is 0, real {unit}." if real else "The reference condition is 1.")
    if groups:
        lines = (f"The gap ladder of a lure in a group: " + ("0 real groups (recordings), " if real else "")
                 + "1 fish groups (burst-and-coast virtual fish, [condition] fish), 3 DLI-ideal in a group (one DLI "
                 "agent, a kinematic lure, among N − 1 virtual fish), 4 DLI-BP in a group (the DLI drives PID, "
                 "firmware, wheels and magnet of one lure in the MuJoCo twin's arena; the fish see the physical "
                 "lure and each other). Every distance is over the pair's six observables (every pair of a group) "
                 "and the group's nine. ")
    else:
        lines = ("The gap ladder of a biohybrid pair: " + ("0 real pairs (recordings), " if real else "")
                 + "1 fish pairs (burst-and-coast virtual fish), 2 DLI simulated pairs, "
                 "3 DLI-ideal (DLI agent + virtual fish, kinematic lure), 4 DLI-BP (the DLI drives PID, firmware, "
                 "wheels and magnet in the MuJoCo twin; the fish sees the physical lure), 5 DLI-BP-tracked (as 4, "
                 "through the rendered cameras and the tracker). ")
    intro = ((f"**{SMOKE_TEST[0].upper() + SMOKE_TEST[1:]}** (`--quick`).\n\n" if quick else "") + lines + ref_text)
    title = "lurebot-sim gap report" + (f" — {SMOKE_TEST}" if quick else "")
    an.write_report(conditions, out_dir, extra_sections=sections, n_boot=n_boot, n_perm=n_perm, seed=seed,
                    title=title, intro=intro,
                    reference=_label(reference) if reference in episodes else None)  # else the first condition
    out = {"gaps": rows, "physics": diag, "skipped": skipped, "split_half": splits, "reference": reference,
           "reference_data": reference_info, "conditions": {k: len(v) for k, v in episodes.items()},
           "perception_models": models}
    if quick:
        out["smoke_test"] = SMOKE_TEST
    return out


def perception_models(episodes: dict[str, list]) -> dict[str, str]:
    """Per modelled condition, which perception error model its episodes ran and how that model's validation
    against rendered episodes ended (the episode files' ``perception_model``); a rung with more modelled seconds
    than the validation had is said to be beyond it (its floor lies below the one the model was validated within)."""
    out = {}
    for name, eps in episodes.items():
        rec = next((ep.metadata.get("perception_model") for ep in eps if ep.metadata.get("perception_model")), None)
        if not rec:
            continue
        v = rec.get("validation") or {}
        what = f"perception error model {rec.get('model_file', 'error_model.json')}"
        if v.get("H_mean") is None:
            out[name] = f"{what}, not validated"
            continue
        n = v.get("episodes") or ["?", "?"]
        out[name] = (f"{what}, validated against rendered episodes ({n[0]} tracked, {n[1]} modelled): "
                     f"H {v['H_mean']:.3f} ± {v.get('H_mean_se') or math.nan:.3f} against its floor p95 "
                     f"{v['floor_p95_mean']:.3f}: " + ("within it" if v.get("within_floor") else "NOT within it"))
        seconds = v.get("seconds") or [None, None]
        here = sum(float(getattr(ep, "duration", 0.0)) for ep in eps)
        if seconds[1] and here > 1.01 * float(seconds[1]):
            out[name] += (f"; this rung's {here:.0f} s of modelled episodes exceed the validation's {float(seconds[1]):.0f} s: "
                          "its floor lies below the one the model was validated within, and a gap it resolves may be "
                          "the model's (validate at this size: docs/perception.md, 'The perception error model')")
    return out


def format_summary(summary: dict[str, Any]) -> str:
    lines = []
    if summary.get("quick") or summary.get("smoke_test"):
        lines.append(SMOKE_TEST)
    n_obs = len(summary["gaps"][0]["per_observable"]) if summary["gaps"] else 6
    lines.append(f"gap ladder (mean H over {n_obs} observables ± bootstrap SE; floor: size-matched permutation floor "
                 "mean, p95; excess = H − floor mean; p: permutation p-value):")
    for r in summary["gaps"]:
        se = f" ± {r['H_se']:.3f}" if math.isfinite(r["H_se"]) else " (no SE)"
        lines.append(f"  {r['gap']:<10} H({_label(r['a'])}, {_label(r['b'])}) = {r['H']:.3f}{se}; floor "
                     f"{_f3(r['floor_mean'])} (p95 {_f3(r['floor_p95'])}), excess {_f3(r['excess'])}, "
                     f"p = {_p(r['p_value'])}: {_words(r)}")
        if not math.isfinite(r["H_se"]) and r["se_note"]:
            lines.append(f"  {'':<10} {r['se_note']}")
        sw = _split_words(r)
        if sw:
            lines.append(f"  {'':<10} {sw}")
    for name, d in summary["physics"].items():
        e, s = d["per_episode"]["lure_error_cm"], d["per_episode"]["slip_rate_per_min"]
        lines.append(f"  {_label(name)}: lure tracking error {_fmt(e['mean'], e['se'])} cm, "
                     f"slip rate {_fmt(s['mean'], s['se'])} /min")
    for name, why in summary.get("perception_models", {}).items():
        lines.append(f"  {_label(name)}: {why}")
    for name, why in summary["skipped"].items():
        lines.append(f"  {_label(name)}: {why}")
    return "\n".join(lines)
