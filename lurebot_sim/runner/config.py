"""Experiment files: an ``experiments/*.toml`` file validated into a typed :class:`Experiment`.

An experiment is data. Every table is one room's dataclass, declared once with
:mod:`lurebot_sim.tables` (each key's type, default, bounds and the reason for
them): the runner's own tables here (``[experiment]``, ``[condition]``,
``[execution]``, the runner's keys of ``[dli]``, ``[perception]``, ``[sweep]``,
``[pareto]``, ``[gap]``, ``[twin]``), ``[physics]`` the model's parameter table
and the firmware's constants (:func:`lurebot_sim.physics.scene.read_physics_table`),
``[pid]`` :class:`PIDConfig`, the behaviour's keys of ``[dli]``
:class:`BehaviourConfig`, ``[fish]`` :class:`BurstCoastParams`, ``[link]``
:class:`LinkConfig`, ``[controller]`` the lure controller's :class:`TrackerConfig`;
a ``tracking_validation`` file's tables are the perception room's
(:func:`lurebot_sim.perception.validation.read_validation`). :func:`validate`
reads each table into its dataclass, so the values are checked once, by the check
that also runs when the dataclass is built from Python or a command-line setting
(:func:`apply_settings`), and the experiment holds the dataclasses: nothing
downstream parses a table again. An unknown table or key, a wrong type or a value
out of its bound is a :class:`ConfigError` naming the file, the table, the key and
the value (with the closest known name); every value a sweep may give a key is
checked the same way, so a bad value fails before any work starts.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable

from lurebot_sim.controllers.dli_behaviour import BehaviourConfig
from lurebot_sim.controllers.pid import PIDConfig
from lurebot_sim.controllers.ring_behaviours import RingBehaviourConfig
from lurebot_sim.controllers.tracking import TrackerConfig, controller_of
from lurebot_sim.fish import BurstCoastParams
from lurebot_sim.physics.link import LinkConfig
from lurebot_sim.runner.conditions import CONDITIONS
from lurebot_sim.tables import Table, TableError, bounds, check_keys, parse_setting, problem, read_toml, suggest, value

KINDS = ("episodes", "sweep", "gap", "tracking_validation")
SWEEP_METHODS = ("grid", "random", "optuna", "nsga2")
#: Scores a sweep point produces (see :mod:`lurebot_sim.runner.scores`); the objective is one of them.
SWEEP_SCORES = ("lure_error_cm", "slip_rate_per_min", "physics_gap_h", "lure_jerk_rms")


class ConfigError(ValueError):
    """An experiment file is malformed; the message names the file, table and key."""


# --------------------------------------------------------------------------- the runner's own tables


def _registered(v):
    return None if v in CONDITIONS else f"must be a registered condition, one of {list(CONDITIONS)}"


def _rungs(v):
    bad = [c for c in v if c not in CONDITIONS.rungs()]
    if not v or bad or len(set(v)) != len(v):
        return ("must name at least one condition" if not v else
                f"not rung(s) of the ladder: {bad}; the rungs: {list(CONDITIONS.ladder())} (pairs), "
                f"{list(CONDITIONS.ladder(groups=True))} (groups)" if bad else
                "lists a condition twice")
    return None


def _scores(v):
    if not v or not all(isinstance(x, str) for x in v):
        return f"must be a non-empty list of score names, from {list(SWEEP_SCORES)}"
    bad = [x for x in v if x not in SWEEP_SCORES]
    if bad:
        return f"unknown score(s) {bad}; the scores: {list(SWEEP_SCORES)}"
    return "must name at least two different scores" if len(set(v)) != len(v) or len(v) < 2 else None


def _look(v):
    if v == "":
        return None
    from lurebot_sim.perception.realism import look_names  # OpenCV: only when a look is named

    return None if v in look_names(512) else f"must be '' or one of {look_names(512)} (measured at the twin's 512 px)"


def _estimators():
    from lurebot_sim.perception.estimator import ESTIMATORS

    return ESTIMATORS


def _tracker_settings(v):
    from lurebot_sim.perception.tracker import TrackerConfig  # the keys are the tracker's

    return problem(TrackerConfig.from_table, v)


def _estimator_settings(v):
    from lurebot_sim.perception.estimator import EstimatorConfig  # the keys are the estimator's

    return problem(EstimatorConfig.from_table, v)


@dataclass(frozen=True)
class ExperimentTable(Table):
    """``[experiment]``."""

    kind: str = value(kind=str, choices=KINDS, doc="what the file runs")
    name: str | None = value(None, kind=str, optional=True, doc="a name for outputs (default: the file's stem)")
    seed: int = value(0, 0, doc="root seed; every episode's seed derives from it")
    description: str = value("", doc="free text")
    out: str | None = value(None, kind=str, optional=True,
                            doc="default output folder (relative to the working directory)")


@dataclass(frozen=True)
class ConditionTable(Table):
    """``[condition]``: which condition's episodes, how many, how long."""

    name: str = value(kind=str, test=_registered, doc="which condition (docs/runner.md, \"Conditions\")")
    episodes: int = value(4, 1, doc="number of episodes")
    duration: float = value(60.0, 0.0, unit="s", lo_open=True, doc="seconds of simulated time per episode")
    record_every: int = value(1, 1, doc="keep one sample in N control steps (physics conditions)")
    chunk: float = value(600.0, 0.0, unit="s", lo_open=True,
                         doc="seconds of samples held in memory before they are written (long episodes)")
    lockstep: int = value(4, 1, doc="DLI-BP episodes stepped side by side in one process, sharing batched DLI calls")
    fish: int = value(6, 0, doc="virtual fish per episode of fish_groups (at least 2; their arena and neighbour "
                                "rule: [fish]) and of plos2019 (0: the lure alone)")


@dataclass(frozen=True)
class ExecutionTable(Table):
    """``[execution]``: where the work runs (never what it gives)."""

    executor: str = value("local", choices=("local", "dask", "ray"), doc="where episodes/points run")
    address: str = value("", doc="scheduler address for dask ('' = start a LocalCluster) or ray ('' = ray.init())")
    workers: int = value(0, 0, doc="processes (local) or LocalCluster workers; 0 = all cores")
    progress: bool = value(True, doc="show a progress bar")
    backend: str = value("single", choices=("single", "batch"), doc="how DLI-BP episodes step: 'single' (a twin "
                         "each, lockstep groups in threads) or 'batch' (many in one MuJoCo batch, controllers "
                         "vectorised; the same episodes bit for bit, docs/batch.md)")
    batch_episodes: int = value(32, 1, doc="DLI-BP episodes per batch with backend = 'batch' (whole lockstep "
                                "groups: rounded up to a multiple of [condition] lockstep)")


@dataclass(frozen=True)
class DLITable(Table):
    """The runner's keys of ``[dli]``; the others are the behaviour's (:class:`BehaviourConfig`)."""

    weights: str = value("default", doc="'default' (shipped), a shipped name ('dli_virtual': trained on virtual "
                         "fish) or a path to a .safetensors file")
    batch: int = value(64, 1, doc="episodes stepped together for batched DLI inference (DLI-SP, DLI-ideal)")
    agents: int = value(2, 2, 8, doc="DLI agents per DLI-SP episode: 2 a pair, more a group in the weights' arena "
                        "(docs/dli.md, 'Groups')")
    selection: str = value("closest", choices=("closest", "highest_acc"),
                           doc="groups run with a pair network: whose prediction each agent keeps, its closest "
                               "neighbour's or the narrowest Gaussian's (a set network sees all its neighbours)")


@dataclass(frozen=True)
class PerceptionTable(Table):
    """``[perception]``: the camera model's effects and the look of DLI-BP-tracked."""

    camera_noise: bool = value(False, doc="turn on the camera model's sensor noise")
    blur: bool = value(False, doc="turn on motion blur")
    distortion: bool = value(False, doc="turn on lens distortion")
    look: str = value("", test=_look, doc="top camera rendered with a look and realism profile measured on real "
                      "footage (e.g. fasttrack_14; '' = the plain twin)")
    render: str = value("cropped", choices=("cropped", "full"), doc="rasterise only the boxes about the moving "
                        "bodies ('cropped': the same images, faster) or every pixel of both cameras ('full')")
    tracker: dict = value({}, test=_tracker_settings, doc="the top tracker's settings (keys of lurebot_sim."
                          "perception.tracker.TrackerConfig, e.g. {lure_offset_gain = 0.3}; "
                          "{} = BOBI's)")
    estimator: str = value("", choices=_estimators, doc="state estimation between the tracker and the "
                           "controller: 'kalman' (a constant-velocity filter per identity, docs/perception.md, "
                           "\"State estimation\"); '' = the tracker's poses as they are")
    estimator_settings: dict = value({}, test=_estimator_settings, doc="the estimator's noises and gates (keys of "
                                     "lurebot_sim.perception.estimator.EstimatorConfig; {} = the fitted defaults)")

    def __post_init__(self):
        super().__post_init__()
        if self.estimator_settings and not self.estimator:
            raise TableError("estimator_settings", f"{self.estimator_settings!r} given without an estimator "
                             "(set estimator = \"kalman\")")


@dataclass(frozen=True)
class SweepTable(Table):
    """``[sweep]`` (its ``parameters`` are :attr:`Experiment.sweep_parameters`)."""

    method: str = value("grid", choices=SWEEP_METHODS, doc="grid, random samples, Optuna's adaptive search, or "
                        "Optuna's NSGA-II over several objectives ([pareto])")
    n_points: int = value(0, 0, doc="points to evaluate (random/optuna; grid: 0 = the whole grid)")
    objective: str = value("lure_error_cm", choices=SWEEP_SCORES, doc="score an adaptive search minimises and "
                           "plots show")
    direction: str = value("minimize", choices=("minimize", "maximize"), doc="optimisation direction")
    reference_episodes: int = value(0, 0, doc="DLI-ideal episodes for the physics-gap score (0 = same as "
                                    "[condition].episodes)")
    diverge_radius: float = value(0.40, 0.0, unit="m", lo_open=True, doc="a lure or robot farther than this "
                                  "from the centre marks the point unstable")


@dataclass(frozen=True)
class ParetoTable(Table):
    """``[pareto]``: the objectives and the generation size of an NSGA-II sweep (``[sweep] method = "nsga2"``)."""

    objectives: list = value(["physics_gap_h", "slip_rate_per_min", "lure_error_cm"], test=_scores,
                             doc="scores minimised together (a Pareto front over them)")
    population: int = value(8, 2, doc="trials per NSGA-II generation")


@dataclass(frozen=True)
class GapTable(Table):
    """``[gap]``: the ladder's rungs and sizes (``[gap.quick]``: sizes of ``--quick``, :attr:`Experiment.gap_quick`)."""

    conditions: list = value(list(CONDITIONS.ladder()), test=_rungs, doc="rungs of the ladder to run")
    episodes: int = value(24, 1, doc="episodes per condition (24 × 600 s: model and physics rungs resolve H 0.05)")
    duration: float = value(600.0, 0.0, unit="s", lo_open=True, doc="seconds per episode")
    tracked_episodes: int = value(10, 1, doc="episodes of the tracked condition (rendering is expensive; "
                                  "10 × 300 s: perception and total rungs predicted to resolve H 0.10; their "
                                  "measured floors are 1.5-2 times the prediction, docs/analysis.md)")
    tracked_duration: float = value(300.0, 0.0, unit="s", lo_open=True, doc="seconds per tracked episode")
    bootstrap: int = value(200, 1, doc="bootstrap resamples for the errors")
    agents: int = value(0, 0, 64, "individuals", "a group of more than 64 is beyond every shipped recording",
                        doc="the group ladder: individuals per episode (fish groups N fish, the lure rungs one "
                            "lure and N − 1 fish); 0 = the reference's, or 6 without one; a reference of another "
                            "N is refused")


@dataclass(frozen=True)
class TwinTable(Table):
    """``[twin]``: a named twin preset, whose ``[physics]`` and ``[link]`` values lie under the file's own."""

    preset: str = value(kind=str, doc="a named twin preset (lurebot_sim/physics/presets)")
    arena: str = value("", choices=("", "disc", "ring_2019"),
                       doc="the tank's walls (physics.scene.ARENAS); '' takes the preset's [scene] arena, else the "
                           "shipped disc")


#: The runner's own tables and their dataclasses (what docs/runner.md documents key by key).
RUNNER_TABLES: dict[str, type] = {"experiment": ExperimentTable, "condition": ConditionTable,
                                  "execution": ExecutionTable, "dli": DLITable, "perception": PerceptionTable,
                                  "sweep": SweepTable, "pareto": ParetoTable, "gap": GapTable, "twin": TwinTable}


def _dli(table) -> tuple[DLITable, BehaviourConfig]:
    runner = bounds(DLITable)
    check_keys(table, {**runner, **bounds(BehaviourConfig)})
    return (DLITable.from_table({k: v for k, v in table.items() if k in runner}),
            BehaviourConfig.from_table({k: v for k, v in table.items() if k not in runner}))


def _physics(table) -> dict:
    from lurebot_sim.physics.scene import read_physics_table  # the model's parameter table (MuJoCo)

    return read_physics_table(table)


#: How each table is read into its room's dataclass (a :class:`~lurebot_sim.tables.TableError` names a bad key).
READERS = {**{name: cls.from_table for name, cls in RUNNER_TABLES.items()}, "dli": _dli, "physics": _physics,
           "pid": PIDConfig.from_table, "fish": BurstCoastParams.from_table, "link": LinkConfig.from_table,
           "controller": controller_of, "lure": RingBehaviourConfig.from_table}

_TWIN_TABLES = {"experiment", "execution", "dli", "perception", "physics", "pid", "fish", "link", "twin", "controller",
                "lure"}
#: Which tables each kind may hold (others are an error, so a sweep table in an
#: episodes file is not silently ignored).
ALLOWED_TABLES = {
    "episodes": _TWIN_TABLES | {"condition"}, "sweep": _TWIN_TABLES | {"condition", "sweep", "pareto"},
    "gap": _TWIN_TABLES | {"gap"},
    "tracking_validation": {"experiment", "episode", "camera", "tracker", "motion", "video", "degradation"},
}

#: Tables that exist in a validated experiment only when its file has them (so that files without them keep
#: their settings, manifests and fingerprints): ``[link]`` (the closed loop's delays), ``[twin]`` (a preset) and
#: ``[controller]`` (the lure controller; absent: BOBI's PID of ``[pid]``), ``[pareto]`` (an NSGA-II sweep's
#: objectives; absent: its defaults).
OPTIONAL_TABLES = ("link", "twin", "controller", "pareto", "lure")
#: Tables that override a room's defaults: the record keeps what the file sets of them, as written.
OVERRIDE_TABLES = ("physics", "pid", "fish", "link", "controller", "lure")


# --------------------------------------------------------------------------- the typed result


@dataclass(frozen=True)
class Experiment:
    """A validated experiment file: every table its room's dataclass.

    experiment : ``[experiment]`` (``name`` defaults to the file's stem); condition : ``[condition]`` (None in a
    gap file); execution : ``[execution]``; dli : the runner's keys of ``[dli]`` (weights, batch); behaviour :
    the behaviour's keys of ``[dli]`` (the network's step and the camera period are set where it runs);
    perception : ``[perception]``; physics : the checked ``[physics]`` overrides of ``lurebot_sim.load``
    (physical parameters and firmware constants, a ``[twin]`` preset's under the file's own); pid, fish, link :
    the rooms' dataclasses of ``[pid]``, ``[fish]``, ``[link]``; controller : the tracking controller of
    ``[controller]``, None for BOBI's PID of ``[pid]``; sweep, pareto, gap, twin : their tables where the file
    has them (else None). ``sweep_parameters`` maps a dotted name such as ``"pid.kp_v"`` to a list of values
    (grid) or a range ``{low, high, log}``; ``gap_quick`` holds the ``[gap.quick]`` sizes; ``given`` what the
    file sets of the tables that override a room's defaults (the record keeps them as written).
    """

    experiment: ExperimentTable
    source: str = "<dict>"
    condition: ConditionTable | None = None
    execution: ExecutionTable = field(default_factory=ExecutionTable)
    dli: DLITable = field(default_factory=DLITable)
    behaviour: BehaviourConfig = field(default_factory=BehaviourConfig)
    perception: PerceptionTable = field(default_factory=PerceptionTable)
    physics: dict[str, Any] = field(default_factory=dict)
    pid: PIDConfig = field(default_factory=PIDConfig)
    fish: BurstCoastParams = field(default_factory=BurstCoastParams)
    link: LinkConfig = field(default_factory=LinkConfig)
    controller: TrackerConfig | None = None
    sweep: SweepTable | None = None
    pareto: ParetoTable | None = None
    gap: GapTable | None = None
    twin: TwinTable | None = None
    lure: RingBehaviourConfig | None = None
    sweep_parameters: dict[str, Any] = field(default_factory=dict)
    gap_quick: dict[str, Any] = field(default_factory=dict)
    given: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return self.experiment.kind

    @property
    def arena(self) -> str | None:
        """The tank's walls of ``[twin] arena`` (a preset's ``[scene]``); None: the shipped scene's disc."""
        return (self.twin.arena or None) if self.twin is not None else None

    @property
    def name(self) -> str:
        return self.experiment.name

    @property
    def seed(self) -> int:
        return self.experiment.seed

    @property
    def tables(self) -> dict[str, dict[str, Any]]:
        """Every table as a mapping, defaults filled in (``[physics]``, ``[pid]``, ``[fish]``, ``[link]`` and
        ``[controller]`` hold what the file sets: they are overrides of their rooms' defaults)."""
        out = {"experiment": self.experiment.to_table()}
        if self.kind == "tracking_validation":
            return out
        for name in sorted(ALLOWED_TABLES[self.kind] - {"experiment"}):
            if name in OVERRIDE_TABLES:
                if name in self.given:
                    out[name] = copy.deepcopy(self.given[name])
            elif name == "dli":
                out[name] = {**self.dli.to_table(), **self.behaviour.to_table()}
            elif getattr(self, name) is not None:
                out[name] = getattr(self, name).to_table()
        return out

    def file(self) -> dict[str, Any]:
        """The experiment as the tables of a file, which :func:`validate` reads back into this experiment."""
        raw = self.tables
        if self.sweep is not None:
            raw["sweep"]["parameters"] = copy.deepcopy(self.sweep_parameters)
        if self.gap is not None and self.gap_quick:
            raw["gap"]["quick"] = dict(self.gap_quick)
        return raw

    def with_overrides(self, overrides: dict[str, Any], kind: str | None = None) -> "Experiment":
        """A validated copy with dotted overrides applied (``{"pid.kp_v": 1.2, "condition.episodes": 2}``; a table
        within a table as ``{"gap.quick.episodes": 2}``).

        ``kind`` turns the copy into another kind of experiment (a sweep's base
        condition run as plain episodes); the copy is validated again, so an
        override that is out of range fails with the usual message.
        """
        raw = self.file()
        for dotted, v in overrides.items():
            *tables, key = dotted.split(".")  # a table within a table too: gap.quick.episodes
            where = raw
            for i, name in enumerate(tables):
                where = where.setdefault(name, {})
                if not isinstance(where, dict):
                    raise ConfigError(f"{self.source}: {dotted}: {'.'.join(tables[:i + 1])} is a value, not a table")
            where[key] = v
        if kind is not None and kind != self.kind:
            raw["experiment"]["kind"] = kind
            raw = {t: v for t, v in raw.items() if t in ALLOWED_TABLES.get(kind, raw)}
        return validate(raw, source=self.source, default_name=self.name)

    def fingerprint(self) -> str:
        """A short hash of everything that determines results (used to refuse resuming a changed sweep)."""
        blob = json.dumps({"kind": self.kind, "seed": self.seed, "tables": _drop_execution(self.tables),
                           "sweep_parameters": self.sweep_parameters}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable record of the validated config (goes into episode metadata)."""
        d = {"kind": self.kind, "name": self.name, "seed": self.seed, "source": self.source, "tables": self.tables}
        if self.sweep_parameters:
            d["sweep_parameters"] = copy.deepcopy(self.sweep_parameters)
        return d


def _drop_execution(tables):
    # Where a sweep runs (local or a cluster, how many workers) must not change its results.
    return {k: v for k, v in tables.items() if k not in ("execution",)}


# --------------------------------------------------------------------------- loading


def load_experiment(path: str | Path) -> Experiment:
    """Read and validate an experiment TOML file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such experiment file")
    try:
        raw = read_toml(path)
    except ValueError as exc:  # not text, not TOML: named as a file
        raise ConfigError(str(exc)) from None
    return validate(raw, source=str(path), default_name=path.stem)


#: The conditions of a DLI-BP experiment file (what compare-controllers and fit-estimator take).
DLI_BP_CONDITIONS = ("dli_bp", "dli_bp_tracked")


def load_dli_bp(path: str | Path, what: str) -> Experiment:
    """:func:`load_experiment` of a file that must run DLI-BP episodes (``[condition] name`` one of
    :data:`DLI_BP_CONDITIONS`, not a sweep); another kind is refused (ConfigError) naming the file, ``what`` takes it and
    what the file is, before any work."""
    exp = load_experiment(path)
    name = exp.condition.name if exp.condition is not None else None
    if exp.experiment.kind == "sweep" and name in DLI_BP_CONDITIONS:
        raise ConfigError(f"{path}: {what} takes a DLI-BP experiment file of kind \"episodes\"; this one is a sweep "
                          f"(its points would be ignored): write the point you want as an episodes file")
    if name not in DLI_BP_CONDITIONS:
        is_ = f"[condition] name = {name!r}" if name else f"[experiment] kind = {exp.experiment.kind!r}, no [condition]"
        raise ConfigError(f"{path}: {what} takes a DLI-BP experiment file ([condition] name = \"dli_bp\", e.g. "
                          f"experiments/dli_bp.toml); this one has {is_}")
    return exp


def apply_settings(exp: Experiment, settings: Iterable[str]) -> Experiment:
    """``exp`` with command-line settings ``TABLE.KEY=VALUE`` applied (the value in TOML: ``pid.kp_v=1.2``,
    ``pid.variant="position"``): :meth:`Experiment.with_overrides`, so every value meets the check and gives
    the error it would in the file."""
    try:
        overrides = dict(parse_setting(s) for s in settings)
    except TableError as exc:
        raise ConfigError(f"{exp.source}: setting {exc}") from None
    return exp.with_overrides(overrides) if overrides else exp


class _Refused(Exception):
    """What is wrong with a table, named (``[pid] kp_v: ...``); :func:`validate` adds the file."""


def _read(name: str, table, parse=None):
    try:
        return (parse or READERS[name])(table)
    except TableError as exc:
        raise _Refused(str(TableError(exc.key, exc.message, name))) from None


def validate(raw: dict[str, Any], source: str = "<dict>", default_name: str = "experiment") -> Experiment:
    """Validate a parsed TOML mapping into an :class:`Experiment`; raise :class:`ConfigError` naming the first bad
    field (the file, the table, the key, the value)."""
    try:
        return _build(raw, source, default_name)
    except _Refused as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _build(raw, source, default_name) -> Experiment:
    if not isinstance(raw, dict):
        raise _Refused("the top level must be a table")
    if "experiment" not in raw:
        raise _Refused(f"missing table [experiment] (with at least kind = one of {list(KINDS)})")
    info = _read("experiment", raw["experiment"])
    info = replace(info, name=info.name or default_name)
    allowed = ALLOWED_TABLES[info.kind]
    known = set().union(*ALLOWED_TABLES.values())
    for table in raw:
        if table not in known:
            raise _Refused(f"unknown table [{table}]{suggest(table, known)}; a {info.kind!r} file may hold "
                           f"{sorted(allowed)}")
        if table not in allowed:
            raise _Refused(f"table [{table}] does not belong in a {info.kind!r} file; it may hold {sorted(allowed)}")
    if info.kind == "tracking_validation":
        from lurebot_sim.perception.validation import read_validation  # the perception room's tables

        try:
            read_validation(raw)
        except TableError as exc:
            raise _Refused(str(exc)) from None
        return Experiment(info, source)
    if info.kind in ("episodes", "sweep") and "condition" not in raw:
        raise _Refused(f"missing table [condition] (with name = one of {list(CONDITIONS)})")
    if "twin" in raw:
        raw = _with_preset(raw)
    typed: dict[str, Any] = {}
    given, params, quick = {}, None, {}
    for name in sorted(allowed - {"experiment"}):
        if name in OPTIONAL_TABLES and not raw.get(name):
            continue
        table = raw.get(name, {})
        if name in ("sweep", "gap") and isinstance(table, dict):
            table = dict(table)
            params = table.pop("parameters", None) if name == "sweep" else params
            quick = table.pop("quick", {}) if name == "gap" else quick
        typed[name] = _read(name, table)
        if name in OVERRIDE_TABLES:
            given[name] = dict(table)
    typed["dli"], typed["behaviour"] = typed["dli"]
    ring = info.kind != "gap" and raw["condition"].get("name") in RING_CONDITIONS
    if "lure" in typed and not ring:
        raise _Refused(f"[lure]: the ring behaviours run in the conditions {list(RING_CONDITIONS)}; "
                       f"[condition] name is {raw['condition'].get('name')!r}")
    if ring:
        typed.setdefault("lure", RingBehaviourConfig())
        if typed.get("controller") is not None:
            raise _Refused("[controller]: a ring behaviour drives BOBI's PID of [pid]; leave [controller] out")
        if typed["execution"].backend == "batch":
            raise _Refused("[execution] backend: the ring behaviours run with backend = \"single\"")
    exp = Experiment(info, source, **typed, given=given)
    if info.kind == "sweep":
        exp = replace(exp, sweep_parameters=_sweep_parameters(exp, params))
    if info.kind == "gap":
        check = {k: v for k, v in bounds(GapTable).items() if k != "conditions"}
        quick_gap = _read("gap.quick", quick, lambda t: GapTable.from_table({**exp.tables["gap"], **check_keys(
            t, check)}))
        exp = replace(exp, gap_quick={k: getattr(quick_gap, k) for k in quick})
    _check_controller_backend(exp)
    return exp


#: The conditions whose lure follows a ring behaviour of ``[lure]`` (:mod:`lurebot_sim.controllers.ring_behaviours`).
RING_CONDITIONS = ("plos2019",)


def _check_controller_backend(exp: Experiment) -> None:
    """The batch backend vectorises BOBI's PID only: another ``[controller]`` kind needs backend "single"."""
    kind = exp.controller.kind if exp.controller is not None else "pid"
    swept = [d for d in exp.sweep_parameters if d.startswith("controller.")]
    if (kind != "pid" or swept) and exp.execution.backend == "batch":
        raise _Refused(f"[execution] backend: the batch backend runs BOBI's PID only; "
                       f"[controller] kind = {kind!r}{' (swept)' if swept else ''} runs with backend = \"single\"")


def _with_preset(raw):
    """``raw`` with the ``[twin] preset``'s ``[physics]`` and ``[link]`` values under the file's own (the file wins)."""
    twin = _read("twin", raw["twin"])
    from lurebot_sim.physics.twin_presets import PresetError, load_preset

    try:
        preset = load_preset(twin.preset)
    except PresetError as exc:
        raise _Refused(f"[twin] preset: {exc}") from None
    out = dict(raw)
    arena = preset.get("scene", {}).get("arena")
    if arena and not raw["twin"].get("arena"):
        out["twin"] = {**raw["twin"], "arena": arena}
    for table in ("physics", "link"):
        own = raw.get(table, {})
        if not isinstance(own, dict):
            raise _Refused(f"[{table}]: must be a table; got {type(own).__name__} {own!r}")
        merged = {**preset[table], **own}
        if merged:
            out[table] = merged
    return out


def _sweep_parameters(exp: Experiment, params) -> dict[str, Any]:
    """The checked ``[sweep.parameters]``: each a list of values or a range, every value checked as its table's."""
    method = exp.sweep.method
    if exp.condition.name in RING_CONDITIONS:
        raise _Refused(f"[condition] name: a sweep runs DLI-BP points; {exp.condition.name!r} (a ring behaviour) is "
                       "fitted by calibrate-twin --rig plos2019 instead")
    if exp.condition.name not in CONDITIONS.twin():
        raise _Refused(f"[condition] name: a sweep runs the twin, so the condition must be one of "
                       f"{list(CONDITIONS.twin())}; got {exp.condition.name!r}")
    if exp.pareto is not None and method != "nsga2":
        raise _Refused(f"[pareto]: belongs to an NSGA-II sweep ([sweep] method = \"nsga2\"); the method is {method!r}")
    if method != "grid" and exp.sweep.n_points < 1:
        raise _Refused(f"[sweep] n_points: a {method} sweep needs n_points >= 1")
    loc = "[sweep.parameters]"
    if not params:
        raise _Refused(f"{loc}: a sweep needs at least one parameter, e.g. \"pid.kp_v\" = [0.5, 1.0]")
    if not isinstance(params, dict):
        raise _Refused(f"{loc}: must be a table; got {params!r}")
    out, tables = {}, exp.tables
    for name, spec in params.items():
        table, dot, key = name.partition(".")
        if not dot or not key:
            raise _Refused(f"{loc} {name!r}: a parameter is written table.key, e.g. \"pid.kp_v\"")
        if table not in ALLOWED_TABLES["sweep"] or table in ("experiment", "sweep", "execution"):
            raise _Refused(f"{loc} {name!r}: table {table!r} cannot be swept; sweepable: physics, pid, dli, fish, "
                           "condition")
        if isinstance(spec, list):
            if not spec:
                raise _Refused(f"{loc} {name!r}: empty list of values")
            out[name] = values = list(spec)
        elif isinstance(spec, dict):
            if method == "grid":
                raise _Refused(f"{loc} {name!r}: a grid sweep needs a list of values, not a range {spec!r}")
            try:
                out[name] = Range.from_table(spec).to_table()
            except TableError as exc:
                raise _Refused(f"{loc} {name!r}: {exc}") from None
            values = [out[name]["low"], out[name]["high"]]
        else:
            raise _Refused(f"{loc} {name!r}: give a list of values or a range {{low, high, log}}; got {spec!r}")
        for v in values:  # each value as the table would hold it, checked by the table's own reader
            try:
                _read(table, {**tables.get(table, {}), key: v})
            except _Refused as exc:
                raise _Refused(f"{loc} {name!r} = {v!r}: {exc}") from None
    return out


@dataclass(frozen=True)
class Range(Table):
    """A swept parameter's range ``{low, high, log}`` (random and Optuna sweeps)."""

    low: float = value(kind=float, doc="the range's lower end")
    high: float = value(kind=float, doc="the range's upper end")
    log: bool = value(False, doc="drawn uniformly in the logarithm")

    def __post_init__(self):
        super().__post_init__()
        if not self.low < self.high:
            raise TableError("high", f"need low < high; got low={self.low}, high={self.high}")
        if self.log and self.low <= 0:
            raise TableError("low", f"a log range needs low > 0; got low={self.low}")
