"""Calibrate the twin's unknowns so that its closed loop reproduces the real rig: ``lurebot-sim calibrate-twin``.

The target (``--target paper``) is what the Paper published for the real rig
(docs/facts.md, "Published results"): how DLI-BP (a DLI driving the real robot
and lure with a fish) differs from DLI-SP (two DLI agents, no physics), as the
ratios BP/SP of the mean speed V, wall distance r_w, pair distance d and heading
difference |φ|, and the Hellinger distance H(SP, BP) of each of the six
observables. The twin is scored the same way: its DLI-BP episodes against its
own DLI-SP episodes (which do not depend on the physics: simulated once). With
``--target PATH...`` (recorded DLI-BP pose logs, any format
:func:`lurebot_sim.read_trajectories` reads, BOBI's logger files included) the
twin's DLI-BP is fitted to the recordings themselves: H(twin BP, recorded) per
observable towards 0 and the ratios of the means twin / recorded towards 1.

Objective (both targets): the sum of squared misses in units of the tolerance,
``Σ ((r / r* − 1) / 0.10)² + Σ ((H − H*) / 0.05)²``; every term ≤ 1 is "within
tolerance", and the Paper's own numbers score exactly 0.

The unknowns (:data:`UNKNOWNS`) are the twin's estimated parameters
(``assets/mjcf/README.md``) and the closed loop's link and latency
(:mod:`lurebot_sim.physics.link`), each with a physically plausible range
and its reason. Machinery: Optuna's TPE sampler, because the objective is a
noisy, simulation-based distance between distributions with no gradient, some
unknowns are integers (the latency in control cycles), and a resumable study
(its journal file, :mod:`lurebot_sim.calibration.study`) is what the runner's sweeps and the fish's
calibration use too; MuJoCo's
system-identification tools fit trajectories of one rollout by least squares,
which is not this problem (and this MuJoCo has no ``mujoco.sysid``).
The first trial is always the current twin (the "before" point). Identifiability
is reported per parameter from the spread of the best trials relative to the
range, and from fANOVA importance of the study.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lurebot_sim import cliflags
from lurebot_sim.calibration.study import completed, open_study, run_trials

# --------------------------------------------------------------------------- the Paper's numbers

#: The Paper's means (V cm/s, r_w and d cm, |θ_w| and |φ| degrees; docs/facts.md, "Published results").
PAPER_MEANS_BP = {"V": 8.60, "r_w": 6.05, "theta_w": 86.44, "d": 9.96, "phi": 58.60}
PAPER_MEANS_SP = {"V": 11.06, "r_w": 5.66, "theta_w": 88.07, "d": 7.43, "phi": 38.06}
#: The Paper's Hellinger distances DLI-SP vs DLI-BP per observable (mean 0.11).
PAPER_H = {"V": 0.14, "r_w": 0.04, "theta_w": 0.04, "d": 0.18, "phi": 0.17, "psi": 0.07}
#: Observables whose BP/SP ratio of the means is a target (the Paper gives both means of these).
RATIO_KEYS = ("V", "r_w", "d", "phi")
H_KEYS = ("V", "r_w", "theta_w", "d", "phi", "psi")
#: Tolerances of the calibration: a ratio within 10 % of the target, an H within 0.05.
RATIO_TOL = 0.10
H_TOL = 0.05
#: Observable units in the Paper's tables, from the analysis' SI values.
TO_PAPER_UNITS = {"V": 100.0, "r_w": 100.0, "d": 100.0, "theta_w": 180 / math.pi, "phi": 180 / math.pi,
                  "psi": 180 / math.pi}


@dataclass(frozen=True)
class Target:
    """What the twin's DLI-BP must reproduce.

    kind : ``"paper"`` (ratios BP/SP and H(SP, BP) from the Paper) or ``"logs"`` (recorded DLI-BP:
        ratios twin/recorded towards 1, H(twin, recorded) towards 0).
    ratios, h : the target values per observable.
    hist, means : the recordings' pooled histograms and means (``"logs"`` only).
    """

    kind: str
    ratios: dict
    h: dict
    hist: dict | None = None
    means: dict | None = None
    source: str = "Papaspyros et al. 2024 (docs/facts.md, \"Published results\")"


def paper_target() -> Target:
    return Target("paper", {k: PAPER_MEANS_BP[k] / PAPER_MEANS_SP[k] for k in RATIO_KEYS}, dict(PAPER_H))


def objective_terms(ratios: dict, h: dict, target: Target) -> dict[str, float]:
    """Each miss in units of its tolerance, squared: ``ratio.<key>`` and ``H.<key>`` (≤ 1 = within tolerance)."""
    terms = {}
    for k in RATIO_KEYS:
        terms[f"ratio.{k}"] = ((ratios[k] / target.ratios[k] - 1.0) / RATIO_TOL) ** 2
    for k in H_KEYS:
        terms[f"H.{k}"] = ((h[k] - target.h[k]) / H_TOL) ** 2
    return terms


def objective(ratios: dict, h: dict, target: Target) -> float:
    """The calibration's objective: the sum of :func:`objective_terms` (0 = the target exactly)."""
    return float(sum(objective_terms(ratios, h, target).values()))


# --------------------------------------------------------------------------- the unknowns


@dataclass(frozen=True)
class Unknown:
    """One fitted parameter: where it goes (``physics`` or ``link`` table), its range and why."""

    name: str
    table: str
    lo: float
    hi: float
    reason: str
    log: bool = False
    integer: bool = False

    def suggest(self, trial):
        if self.integer:
            return trial.suggest_int(self.name, int(self.lo), int(self.hi))
        return trial.suggest_float(self.name, self.lo, self.hi, log=self.log)

    def scaled(self, value: float) -> float:
        """The value as a fraction of the range (log-scaled where the search is)."""
        if self.log:
            return (math.log(value) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (value - self.lo) / (self.hi - self.lo)


UNKNOWNS: tuple[Unknown, ...] = (
    Unknown("magnet_moment_robot", "physics", 0.15, 0.60,
            "NdFeB discs 8-12 mm across and 4-6 mm thick (m = Br V / mu0, Br 1.2-1.4 T). The force depends on the "
            "two moments only through their product, so the lure's moment stays at its estimate and this one "
            "carries the product; above 0.6 A m^2 at 16 mm the magnet is too stiff for the 300 Hz step", log=True),
    Unknown("magnet_gap", "physics", 0.016, 0.030,
            "6-10 mm of glass, 2-8 mm of clearance under it, and the magnets' centres 2-3 mm inside their "
            "housings; below 16 mm the strongest magnets of the range need a finer physics step"),
    Unknown("lure_friction", "physics", 0.05, 0.40,
            "a smooth resin or felt skid on wet glass (0.05-0.4); the lure's net weight times this is what "
            "matters, so its buoyancy stays at the hull's displacement"),
    Unknown("lure_blunt_drag", "physics", 0.10, 1.0,
            "ellipsoid model's blunt coefficient: 0.1 is a free streamlined spheroid, 1.0 twice MuJoCo's default "
            "(a hull with fins near the floor)", log=True),
    Unknown("lure_slender_drag", "physics", 0.005, 0.25,
            "ellipsoid model's slender coefficient: up to MuJoCo's default 0.25", log=True),
    Unknown("robot_mass", "physics", 0.05, 0.15,
            "a 5.6 cm robot with two micro steppers, board and battery: 50-150 g"),
    Unknown("wheel_kv", "physics", 0.003, 0.03,
            "the wheel servo standing in for the stepper: from 10 ms to 1 ms to reach the commanded rate", log=True),
    Unknown("max_acceleration", "physics", 1.0, 1.75,
            "BOBI's firmware ramps at most at 1.75 m/s^2 and uses the acceleration the host sends with every "
            "command, which BOBI's robot configuration sets to 1.0 m/s^2"),
    Unknown("command_delay", "link", 0.0, 0.05,
            "BOBI's interface node forwards the latest command when its 65 Hz loop spins (0-15 ms), the radio "
            "carries it, the firmware reads the radio every 10 ms (0-10 ms): 0-50 ms with the radio's own"),
    Unknown("pose_latency", "link", 0, 4,
            "camera exposure and transfer, tracking, and the controller's own 30 Hz loop (not synchronised with "
            "the camera, queue of one pose): 0-4 frames (0-133 ms)", integer=True),
)


def unknown_defaults() -> dict[str, float]:
    """The current twin's values of the unknowns (from the compiled model, the firmware and the link)."""
    from lurebot_sim.physics.firmware import FirmwareConfig
    from lurebot_sim.physics.link import LinkConfig
    from lurebot_sim.physics.scene import parameter_values

    values = parameter_values()
    fw, link = FirmwareConfig(), LinkConfig()
    values.update({"max_acceleration": fw.max_acceleration, "command_delay": link.command_delay,
                   "pose_latency": link.pose_latency})
    return {u.name: values[u.name] for u in UNKNOWNS}


def overrides(values: dict[str, float]) -> dict[str, Any]:
    """Dotted experiment overrides (``physics.magnet_gap``, ``link.pose_latency``...) for fitted values."""
    by_name = {u.name: u for u in UNKNOWNS}
    out = {}
    for name, v in values.items():
        u = by_name[name]
        out[f"{u.table}.{name}"] = int(v) if u.integer else float(v)
    return out


# --------------------------------------------------------------------------- measuring the twin


@dataclass
class Stats:
    """Pooled histograms and means (SI) of a set of episodes."""

    hist: dict
    means: dict
    episodes: int
    seconds: float
    failed: int = 0

    def to_json(self) -> dict:
        return {"means": {k: float(v) for k, v in self.means.items()}, "episodes": self.episodes,
                "seconds": self.seconds, "failed": self.failed}


def stats_of(trajs: Sequence) -> tuple[Stats, Any]:
    """Pooled statistics of episodes (and their ObservableSet, for floors)."""
    from lurebot_sim.analysis.observables import ObservableSet

    oset = ObservableSet.from_trajectories(list(trajs), keep_values=False)
    hist = {k: oset.hist[k].sum(0) for k in H_KEYS}
    means = {}
    for k in H_KEYS:
        m = oset.moments[k].sum(0)
        means[k] = float(m[1] / m[0]) if m[0] else math.nan
    return Stats(hist, means, len(trajs), float(sum(t.duration for t in trajs))), oset


def compare_stats(bp: Stats, ref: Stats, target: Target) -> tuple[dict, dict]:
    """(ratios, H) of twin DLI-BP ``bp`` against ``ref`` (the twin's DLI-SP, or the recordings)."""
    from lurebot_sim.analysis.compare import hellinger

    ratios = {k: bp.means[k] / ref.means[k] for k in RATIO_KEYS}
    h = {k: float(hellinger(ref.hist[k], bp.hist[k])) for k in H_KEYS}
    return ratios, h


#: ``experiments/dli_bp.toml``'s tables (BOBI's stack on the default twin; a test keeps them equal).
DLI_BP = {"dli": {"weights": "default", "var_coef": 1.0, "always_current_pos": False, "frames_per_call": 0},
          "pid": {"variant": "apriori"}}
#: ``experiments/dli_sp.toml``'s ``[dli]`` (a test keeps them equal).
DLI_SP = {"weights": "default", "var_coef": 1.0}


def base_experiment(duration: float, episodes: int, seed: int):
    """DLI-BP as ``experiments/dli_bp.toml`` runs it (BOBI's stack, default twin), sized, on the batch backend."""
    from lurebot_sim.runner.config import validate

    raw = {"experiment": {"kind": "episodes", "name": "calibrate_twin", "seed": int(seed)},
           "condition": {"name": "dli_bp", "episodes": int(episodes), "duration": float(duration)},
           "execution": {"backend": "batch", "workers": 1, "progress": False},
           "dli": dict(DLI_BP["dli"]), "pid": dict(DLI_BP["pid"])}
    return validate(raw, source="<calibrate-twin>")


def run_twin(values: dict | None, *, episodes: int, duration: float, seed: int, network,
             fixed: dict | None = None) -> tuple[Stats, Any, list]:
    """DLI-BP episodes of the twin with ``values`` of the unknowns (None: the twin as it is); batch backend.

    ``fixed``: controller-side settings ("pid.KEY" / "dli.KEY" -> value) of the DLI-BP being fitted (``--set``).
    """
    exp = base_experiment(duration, episodes, seed)
    if values or fixed:
        exp = exp.with_overrides({**(fixed or {}), **(overrides(values) if values else {})})
    st, oset, ok, errors = _run_dli_bp(exp, episodes, network)
    if len(ok) < max(2, episodes // 2):
        raise RuntimeError(f"{len(errors)} of {episodes} episodes failed: {errors[:2]}")
    return st, oset, ok


def _run_dli_bp(exp, episodes: int, network) -> tuple[Stats, Any, list, list[str]]:
    """``episodes`` DLI-BP episodes of ``exp`` stepped together: their statistics (``failed`` counted), observable
    set, the episodes that ran and the errors of those that did not."""
    from lurebot_sim.runner.closed_loop import run_episodes
    from lurebot_sim.runner.seeds import episode_seeds

    results = run_episodes(exp, list(range(episodes)), episode_seeds(exp.seed, episodes), network=network)
    ok = [r for r in results if not isinstance(r, BaseException)]
    errors = [f"{type(r).__name__}: {r}" for r in results if isinstance(r, BaseException)]
    st, oset = stats_of(ok)
    st.failed = len(errors)
    return st, oset, ok, errors


def dli_sp_reference(out: Path, *, episodes: int, duration: float, seed: int, network) -> tuple[Stats, list | None]:
    """The twin's DLI-SP (``experiments/dli_sp.toml``'s settings), simulated once and kept in ``out``."""
    from lurebot_sim.dli.rollout import simulate_dli_pairs

    from lurebot_sim.analysis.observables import OBSERVABLES

    cache = out / "dli_sp_reference.npz"
    # the histograms' bins are part of what the file holds: other bins, another reference
    bins = {o.key: [o.lo, o.hi, o.width] for o in OBSERVABLES if o.key in H_KEYS}
    key = json.dumps({"episodes": episodes, "duration": duration, "seed": seed, "weights": weights_digest(),
                      "bins": bins}, sort_keys=True)
    if cache.is_file():
        z = np.load(cache, allow_pickle=False)
        if str(z["key"]) == key:
            hist = {k: z[f"hist_{k}"] for k in H_KEYS}
            means = {k: float(z[f"mean_{k}"]) for k in H_KEYS}
            return Stats(hist, means, int(z["episodes"]), float(z["seconds"])), None
        print(f"{cache}: made with other settings or DLI weights; simulated again", flush=True)
    trajs = simulate_dli_pairs(network, n_episodes=episodes, duration=duration, seed=seed,
                               var_coef=DLI_SP["var_coef"])
    st, _ = stats_of(trajs)
    out.mkdir(parents=True, exist_ok=True)
    np.savez(cache, key=key, episodes=st.episodes, seconds=st.seconds,
             **{f"hist_{k}": st.hist[k] for k in H_KEYS}, **{f"mean_{k}": st.means[k] for k in H_KEYS})
    return st, trajs


def weights_digest() -> str:
    """A short hash of the shipped default DLI weights (the reference and the fit depend on them)."""
    import hashlib

    from lurebot_sim.dli.model import default_weights_path

    return hashlib.sha256(Path(default_weights_path()).read_bytes()).hexdigest()[:16]


def logs_target(paths: Sequence[str]) -> tuple[Target, Stats]:
    """The target of recorded DLI-BP pose logs: the twin's ratios to their means -> 1, H to them -> 0."""
    from lurebot_sim.trajectories import folder_files, read_trajectories

    files = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            files += folder_files(p)
        elif p.is_file():
            files.append(p)
        else:
            raise FileNotFoundError(f"--target {p}: no such file or folder")
    if not files:
        raise FileNotFoundError(f"--target {list(paths)}: no recordings found")
    trajs = []
    for f in files:
        try:
            trajs.append(read_trajectories(f))
        except Exception as exc:  # noqa: BLE001 - name the file that could not be read
            raise ValueError(f"--target {f}: cannot read it as a recording: {exc}") from None
    st, _ = stats_of(trajs)
    target = Target("logs", {k: 1.0 for k in RATIO_KEYS}, {k: 0.0 for k in H_KEYS}, hist=st.hist, means=st.means,
                    source=f"{len(files)} recorded DLI-BP file(s): {', '.join(str(f) for f in files[:3])}"
                           + (" ..." if len(files) > 3 else ""))
    return target, st


def score(bp: Stats, ref: Stats, target: Target) -> dict:
    ratios, h = compare_stats(bp, ref, target)
    terms = objective_terms(ratios, h, target)
    return {"objective": float(sum(terms.values())), "ratios": ratios, "H": h, "H_mean": float(np.mean(list(h.values()))),
            "terms": terms, "within": {k: bool(v <= 1.0 + 1e-12) for k, v in terms.items()},
            "bp_means": bp.means, "failed_episodes": bp.failed}


# --------------------------------------------------------------------------- the study


def settings_of(args, target: Target) -> dict:
    return {"target": target.kind, "target_source": target.source, "episodes": args.episodes,
            "duration": args.duration, "fit_seed": args.fit_seed, "sp_episodes": args.sp_episodes,
            "sp_duration": args.sp_duration, "sp_seed": args.sp_seed,
            "unknowns": [[u.name, u.table, u.lo, u.hi, u.log, u.integer] for u in UNKNOWNS],
            "ratio_tol": RATIO_TOL, "h_tol": H_TOL, **({"fixed": dict(args.fixed)} if args.fixed else {})}


def _line(prefix: str, s: dict) -> str:
    r = " ".join(f"{k} {s['ratios'][k]:.3f}" for k in RATIO_KEYS)
    h = " ".join(f"{k} {s['H'][k]:.3f}" for k in H_KEYS)
    return f"{prefix} objective {s['objective']:.2f} | ratios {r} | H {h}"


def identifiability(study, top: int, unknowns: Sequence[Unknown] = UNKNOWNS) -> dict:
    """Per parameter: best value, SD and range of the ``top`` best trials (as a fraction of the range), importance."""
    import optuna

    done = completed(study)
    done.sort(key=lambda t: t.value)
    best = done[:max(2, min(top, len(done)))]
    note = ""
    try:
        # PED-ANOVA: how much each parameter sets the best 10 % of the trials apart (no scikit-learn needed).
        from optuna.importance import PedAnovaImportanceEvaluator, get_param_importances

        imp = get_param_importances(study, evaluator=PedAnovaImportanceEvaluator()) if len(done) >= 10 else {}
    except Exception as exc:  # noqa: BLE001 - importance is a diagnostic; its failure is reported, not hidden
        imp, note = {}, f"importance not computed: {type(exc).__name__}: {exc}"
    from scipy.stats import spearmanr

    y = np.array([t.value for t in done])
    out = {}
    for u in unknowns:
        vals = np.array([t.params[u.name] for t in best], float)
        frac = np.array([u.scaled(v) for v in vals])
        spread = float(frac.max() - frac.min())
        x = np.array([t.params[u.name] for t in done], float)
        rho = float(spearmanr(x, y).statistic) if len(done) > 2 and np.ptp(x) > 0 else math.nan
        out[u.name] = {"best": float(done[0].params[u.name]), "top_mean": float(vals.mean()),
                       "top_sd": float(vals.std(ddof=1)) if len(vals) > 1 else math.nan,
                       "top_min": float(vals.min()), "top_max": float(vals.max()),
                       "top_spread_of_range": spread, "importance": float(imp.get(u.name, math.nan)),
                       "rank_correlation": rho, "pinned": bool(spread < 0.35)}
    return {"top_trials": len(best), "parameters": out, "importance_note": note,
            "note": "pinned = the best trials agree within 35 % of the range (log scale where searched); "
                    "importance: PED-ANOVA of the best 10 %; rank_correlation: Spearman of value and objective "
                    "over all trials (TPE samples near its best, so both are weaker evidence than a designed scan)"}


def fit(args) -> int:
    import optuna

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from lurebot_sim.runner.closed_loop import load_network

    network = load_network("default")
    if args.target == ["paper"]:
        target, ref = paper_target(), None
    else:
        target, ref = logs_target(args.target)
    settings = settings_of(args, target)
    journal = out / "study.journal"
    if args.fresh and journal.exists():
        journal.unlink()
    # Before the DLI-SP reference is simulated: a study of other settings is refused at once (trial 0: the twin as it is).
    study = open_study(journal, "calibrate_twin", settings, first=unknown_defaults(),
                       sampler=optuna.samplers.TPESampler(seed=args.sampler_seed, multivariate=True,
                                                          n_startup_trials=args.startup))
    t0 = time.perf_counter()
    if target.kind == "paper":
        ref, _ = dli_sp_reference(out, episodes=args.sp_episodes, duration=args.sp_duration, seed=args.sp_seed,
                                  network=network)
        print(f"DLI-SP reference: {ref.episodes} x {args.sp_duration:.0f} s (seed {args.sp_seed}), "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    finished = completed(study)
    if finished:
        print(f"resuming: {len(finished)} trial(s) in {journal}, {max(0, args.trials - len(finished))} to go",
              flush=True)

    def run_trial(trial):
        values = {u.name: u.suggest(trial) for u in UNKNOWNS}
        t = time.perf_counter()
        try:
            bp, _, _ = run_twin(values, episodes=args.episodes, duration=args.duration, seed=args.fit_seed,
                                network=network, fixed=args.fixed)
        except (RuntimeError, ValueError) as exc:
            print(f"trial {trial.number}: failed ({type(exc).__name__}: {str(exc)[:160]})", flush=True)
            raise
        s = score(bp, ref, target)
        trial.set_user_attr("score", json.loads(json.dumps(s)))
        trial.set_user_attr("wall_s", time.perf_counter() - t)
        best = min([s["objective"]] + [x.value for x in completed(study)])
        print(_line(f"trial {trial.number + 1}/{args.trials} ({time.perf_counter() - t:.0f} s, best {best:.2f}):", s),
              flush=True)
        return s["objective"]

    with cliflags.bar(args.trials, "calibrate-twin", cliflags.progress(args), "trials",
                      initial=min(len(finished), args.trials)) as bar:
        run_trials(study, run_trial, args.trials, progress=lambda i, n, best: bar.update(1))
    done = completed(study)
    if not done:
        print("error: no trial finished", file=sys.stderr)
        return 1
    best = min(done, key=lambda t: t.value)
    ident = identifiability(study, args.top)
    report = {"settings": settings, "trials": len(done), "best_trial": best.number, "best_values": best.params,
              "fit_score": best.user_attrs["score"], "identifiability": ident,
              "before_fit_score": study.trials[0].user_attrs.get("score"),
              "code_version": study.user_attrs.get("code_version")}
    cached = out / "holdout.json"
    key = json.loads(json.dumps({"settings": settings, "best": best.number, "values": best.params,
                                 "seed": args.holdout_seed}, default=float))
    earlier = json.loads(cached.read_text()) if args.holdout_seed is not None and cached.is_file() else {}
    if earlier.get("key") == key:
        report["holdout"] = earlier["holdout"]  # the same best trial, scored already
        print("held-out scores of this best trial: from", cached, flush=True)
    elif args.holdout_seed is not None:
        t = time.perf_counter()
        before, before_set, _ = run_twin(None, episodes=args.episodes, duration=args.duration, seed=args.holdout_seed,
                                         network=network, fixed=args.fixed)
        after, after_set, _ = run_twin(best.params, episodes=args.episodes, duration=args.duration,
                                       seed=args.holdout_seed, network=network, fixed=args.fixed)
        report["holdout"] = {"seed": args.holdout_seed, "before": score(before, ref, target),
                             "after": score(after, ref, target)}
        report["holdout"]["floors"] = _floors(before_set, after_set)
        cached.write_text(json.dumps({"key": key, "holdout": report["holdout"]}, default=float))
        print(_line("held-out, before:", report["holdout"]["before"]), flush=True)
        print(_line("held-out, after: ", report["holdout"]["after"]), flush=True)
        print(f"held-out evaluation {time.perf_counter() - t:.0f} s", flush=True)
    report = json.loads(json.dumps(report, default=float))
    (out / "calibration.json").write_text(json.dumps(report, indent=1, sort_keys=True))
    (out / "calibration.md").write_text(table_markdown(report, target))
    print(table_markdown(report, target))
    if args.write_preset:
        path = write_preset(args.write_preset, report, args)
        print(f"preset written: {path}")
    return 0


def _floors(before_set, after_set) -> dict:
    """H between the two halves of the episodes of each twin set: the resolution of an H at half these sizes."""
    from lurebot_sim.analysis.compare import hellinger

    out = {}
    for name, oset in (("before", before_set), ("after", after_set)):
        n = len(oset.episodes)
        a, b = list(range(0, n, 2)), list(range(1, n, 2))
        out[name] = {k: float(hellinger(oset.hist[k][a].sum(0), oset.hist[k][b].sum(0))) for k in H_KEYS}
    return out


def table_markdown(report: dict, target: Target) -> str:
    lines = ["| | " + " | ".join(f"ratio {k}" for k in RATIO_KEYS) + " | " + " | ".join(f"H {k}" for k in H_KEYS)
             + " | H mean | objective |", "|---" * (len(RATIO_KEYS) + len(H_KEYS) + 3) + "|"]

    def row(name, s):
        return (f"| {name} | " + " | ".join(f"{s['ratios'][k]:.3f}" for k in RATIO_KEYS) + " | "
                + " | ".join(f"{s['H'][k]:.3f}" for k in H_KEYS) + f" | {s['H_mean']:.3f} | {s['objective']:.2f} |")

    t = {"ratios": target.ratios, "H": target.h, "H_mean": float(np.mean(list(target.h.values()))), "objective": 0.0}
    lines.append(row("target", t))
    if report.get("before_fit_score"):
        lines.append(row("before (fit seeds)", report["before_fit_score"]))
    lines.append(row("after (fit seeds)", report["fit_score"]))
    if "holdout" in report:
        lines.append(row("before (held-out)", report["holdout"]["before"]))
        lines.append(row("after (held-out)", report["holdout"]["after"]))
    lines.append("")
    lines.append("| parameter | best | top-trial mean ± SD | top-trial range | spread / range | importance "
                 "| rank corr. | pinned |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for name, p in report["identifiability"]["parameters"].items():
        lines.append(f"| {name} | {p['best']:.4g} | {p['top_mean']:.4g} ± {p['top_sd']:.2g} | "
                     f"{p['top_min']:.4g}–{p['top_max']:.4g} | {p['top_spread_of_range']:.2f} | "
                     f"{p['importance']:.2f} | {p.get('rank_correlation', math.nan):+.2f} | "
                     f"{'yes' if p['pinned'] else 'no'} |")
    return "\n".join(lines) + "\n"


def write_preset(name: str, report: dict, args) -> Path:
    """The fitted values as a named twin preset with its provenance (lurebot_sim/physics/presets/<name>.toml)."""
    from lurebot_sim.calibration.fish_cli import dumps_toml
    from lurebot_sim.provenance import code_version

    values = report["best_values"]
    by_name = {u.name: u for u in UNKNOWNS}
    ident = report["identifiability"]["parameters"]
    code = report.get("code_version") or code_version()

    hold = report.get("holdout", {})
    prov = {"command": cliflags.command("calibrate-twin"),
            "commit": code.get("commit") or "", "target": report["settings"]["target_source"],
            "fit_seed": args.fit_seed, "holdout_seed": args.holdout_seed if args.holdout_seed is not None else -1,
            "sp_seed": args.sp_seed, "episodes": args.episodes, "duration_s": args.duration,
            "trials": report["trials"], "fit_objective": report["fit_score"]["objective"],
            "holdout_objective": hold.get("after", {}).get("objective", math.nan),
            "holdout_objective_before": hold.get("before", {}).get("objective", math.nan),
            "controller": "; ".join(f"{k} = {json.dumps(v)}" for k, v in sorted(args.fixed.items()))
            if args.fixed else "experiments/dli_bp.toml as it is",
            "uncertainty": "SD of the fitted value over the best trials (top_sd); spread as a fraction of the range; "
                           "importance: fANOVA over the study"}
    for sub, src in (("holdout_ratios", hold.get("after", {}).get("ratios", {})),
                     ("holdout_H", hold.get("after", {}).get("H", {}))):
        if src:
            prov[sub] = src
    # Full precision (repr): the preset reproduces the scored episodes bit for bit.
    prov["fitted"] = {n: {"value": values[n], **{k: ident[n][p] for k, p in (
        ("top_sd", "top_sd"), ("top_min", "top_min"), ("top_max", "top_max"), ("spread_of_range", "top_spread_of_range"),
        ("importance", "importance"), ("pinned", "pinned"))}} for n in by_name}
    doc = {table: {n: int(values[n]) if u.integer else float(values[n]) for n, u in by_name.items() if u.table == table}
           for table in ("physics", "link")}
    text = dumps_toml({**doc, "provenance": prov}, comment=(
        f"Twin preset {name!r}: the twin's unknowns fitted by `lurebot-sim calibrate-twin` so that its\nDLI-BP "
        f"reproduces the target below (docs/twin_calibration.md). Use it with [twin] preset = \"{name}\"."))
    path = preset_path(name)
    path.write_text(text)
    return path


#: BOBI's controller-side settings that ``experiments/dli_bp.toml`` does not use (docs/control.md), for ``--diagnose``.
DIAGNOSTICS = {
    "dli.var_coef = 0 (BOBI's final runs: mean prediction)": {"dli.var_coef": 0.0},
    "pid.derivative_kick = true (BOBI's PID)": {"pid.derivative_kick": True},
    "dli.frames_per_call = 4 (BOBI's one frame in four)": {"dli.frames_per_call": 4},
}


def diagnose(args) -> int:
    """Score a preset with each of :data:`DIAGNOSTICS` added, on the held-out seed (``--diagnose PRESET``).

    ``--set`` settings apply to every row, under each diagnostic's own.
    """
    from lurebot_sim.physics.twin_presets import load_preset
    from lurebot_sim.runner.closed_loop import load_network

    out = Path(args.out)
    network = load_network("default")
    ref, _ = dli_sp_reference(out, episodes=args.sp_episodes, duration=args.sp_duration, seed=args.sp_seed,
                              network=network)
    target = paper_target()
    preset = load_preset(args.diagnose)
    base = {f"{table}.{k}": v for table in ("physics", "link") for k, v in preset[table].items()}
    seed = args.holdout_seed if args.holdout_seed is not None else args.fit_seed
    from lurebot_sim.provenance import code_version

    report = {"_code_version": code_version(), "_weights": weights_digest(), "_seed": seed,
              "_fixed": dict(args.fixed)}
    for name, extra in {"the preset": {}, **DIAGNOSTICS}.items():
        exp = base_experiment(args.duration, args.episodes, seed).with_overrides({**base, **args.fixed, **extra})
        st, _, _, _ = _run_dli_bp(exp, args.episodes, network)
        report[name] = score(st, ref, target)
        print(_line(f"{name}:", report[name]), flush=True)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"diagnostics_{Path(args.diagnose).stem}.json"
    path.write_text(json.dumps(json.loads(json.dumps(report, default=float)), indent=1, sort_keys=True))
    print(f"written: {path}")
    return 0


# --------------------------------------------------------------------------- the command


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--target", nargs="+", default=["paper"],
                        help="'paper' (the Paper's DLI-BP vs DLI-SP shifts) or recorded DLI-BP pose logs (files "
                             "or folders; BOBI's logger format and every format read_trajectories reads)")
    parser.add_argument("--trials", type=cliflags.count, default=40,
                        help="Optuna trials in all (a resumed study counts its own)")
    parser.add_argument("--startup", type=cliflags.nonneg, default=12, help="random trials before TPE models the objective")
    parser.add_argument("--episodes", type=cliflags.at_least(2), default=8,
                        help="DLI-BP episodes per trial (at least 2: an H needs both halves)")
    parser.add_argument("--duration", type=cliflags.simulated("s"), default=300.0, help="seconds per DLI-BP episode")
    parser.add_argument("--fit-seed", type=cliflags.nonneg, default=101, help="experiment seed of the fitting episodes")
    parser.add_argument("--holdout-seed", type=int, default=202,
                        help="experiment seed of the held-out episodes scoring before and after (-1: skip)")
    parser.add_argument("--sp-episodes", type=cliflags.count, default=16, help="DLI-SP reference episodes (simulated once)")
    parser.add_argument("--sp-duration", type=cliflags.simulated("s"), default=600.0, help="seconds per DLI-SP episode")
    parser.add_argument("--sp-seed", type=cliflags.nonneg, default=303, help="seed of the DLI-SP reference")
    parser.add_argument("--sampler-seed", type=cliflags.nonneg, default=0, help="seed of Optuna's sampler")
    parser.add_argument("--top", type=cliflags.count, default=6, help="best trials whose spread measures identifiability")
    cliflags.add_out(parser, resumable=True, what="folder of the study journal and the report")
    cliflags.add_set(parser, "the DLI-BP being fitted, controller side ([pid] and [dli] keys), e.g. "
                     "pid.derivative_kick=true for BOBI's PID; recorded in the study and the preset")
    cliflags.add_progress(parser)
    parser.add_argument("--write-preset", default=None, metavar="NAME",
                        help="write the fitted values as lurebot_sim/physics/presets/NAME.toml")
    parser.add_argument("--rig", default="lurebot", choices=("lurebot", "plos2019"),
                        help="'lurebot' (the DLI-BP rig) or 'plos2019': the 2019 ring corridor, --target the folder "
                             "of the 2019 group trials (../shared/data/groups), fitted on the Despotic lure's own "
                             "observables (docs/twin_calibration.md, \"The 2019 rig\")")
    parser.add_argument("--fit-trials", type=int, nargs="+", default=[1, 2, 3, 4],
                        help="plos2019: the Despotic trials (numbers) fitted")
    parser.add_argument("--holdout-trials", type=int, nargs="+", default=[5, 6, 7, 8],
                        help="plos2019: the Despotic trials (numbers) held out")
    parser.add_argument("--fish", type=cliflags.nonneg, default=0,
                        help="plos2019: virtual fish in the Despotic episodes (the Despotic lure ignores them and "
                             "they move no body: 0 gives the same lure)")
    parser.add_argument("--tracking-noise", type=cliflags.fraction,
                        default=None, metavar="M",
                        help="plos2019: Gaussian position noise added to the twin's lure at 15 frames/s, m per axis "
                             "(default: the noise recorded on the fit trials' Despotic lure, handed on as it is)")
    parser.add_argument("--diagnose", default=None, metavar="PRESET",
                        help="no fit: score PRESET alone and with each of BOBI's controller-side settings the "
                             "default DLI-BP does not use, on the held-out seed")


#: Tables whose keys ``--set`` may fix: what the controller does, not the twin's physics.
SETTABLE = ("pid", "dli")


def parse_settings(items) -> dict[str, Any]:
    """``TABLE.KEY=VALUE`` settings (:func:`lurebot_sim.cliflags.settings`) of :data:`SETTABLE` tables as
    overrides, checked against the experiment's tables."""
    fixed = cliflags.settings(items, SETTABLE)
    if fixed:
        base_experiment(1.0, 2, 0).with_overrides(fixed)  # an unknown key or a bad value is refused here, named
    return fixed


def preset_path(name: str) -> Path:
    """Where ``--write-preset NAME`` writes (``lurebot_sim/physics/presets/NAME.toml``), checked before any work: a
    plain name (letters, digits, ``_``, ``-``) and a presets folder this user may write into (ValueError)."""
    import os
    import re

    from lurebot_sim.physics.twin_presets import PRESET_DIR

    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]*", name or ""):
        raise ValueError(f"--write-preset {name!r}: a preset's name is letters, digits, '_' and '-' (it becomes "
                         f"{PRESET_DIR}/NAME.toml)")
    if not os.access(PRESET_DIR, os.W_OK):
        raise ValueError(f"--write-preset {name}: the presets folder {PRESET_DIR} is not writable here (an installed "
                         f"package?); run without --write-preset and copy the fit from --out's report")
    return PRESET_DIR / f"{name}.toml"


def run(args) -> int:
    """The LureBot rig's fit (``calibrate-twin`` without ``--rig plos2019``; the verb,
    :func:`lurebot_sim.calibration.ring_lure.run`, has checked ``--write-preset`` and the episodes' size)."""
    cliflags.check_simulated(f"--sp-episodes {args.sp_episodes} x --sp-duration {args.sp_duration:g}",
                             args.sp_episodes * args.sp_duration)
    if args.holdout_seed is not None and args.holdout_seed < 0:
        args.holdout_seed = None
    if args.holdout_seed is not None and args.holdout_seed == args.fit_seed:
        raise ValueError(f"--holdout-seed must differ from --fit-seed ({args.fit_seed}): held-out means other episodes")
    if args.target != ["paper"] and "paper" in args.target:
        raise ValueError("--target is 'paper' or recording paths, not both")
    with cliflags.naming("--set"):
        args.fixed = parse_settings(args.settings)
    return diagnose(args) if args.diagnose else fit(args)
