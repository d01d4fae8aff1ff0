"""Experiment files: read an ``experiments/*.toml`` file and validate it into a typed config.

An experiment is data. Every table and key the runner understands is declared
once in :data:`SCHEMA`; anything else, a wrong type or an out-of-range value is
a :class:`ConfigError` whose message names the file, the table, the key and the
value. The rooms' tables are checked by the rooms' own parsers, next to the
dataclasses they fill, with their plausibility bounds: ``[physics]`` by
:func:`lurebot_sim.physics.scene.read_physics_table` (physical parameters and
firmware constants), ``[pid]`` by :meth:`PIDConfig.from_table`, the behaviour's
keys of ``[dli]`` by :meth:`BehaviourConfig.from_table`, ``[fish]`` by
:meth:`BurstCoastParams.from_table`; every value a sweep may give a key is
checked the same way. :func:`validate` runs all of it, from Python as from the
command line, so a bad value fails before any work starts, not inside a worker.
Conditions are looked up in the registry (:mod:`lurebot_sim.runner.conditions`).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from lurebot_sim.controllers.dli_behaviour import TABLE_BOUNDS as BEHAVIOUR_KEYS
from lurebot_sim.controllers.dli_behaviour import BehaviourConfig
from lurebot_sim.physics.link import LinkConfig
from lurebot_sim.controllers.pid import PIDConfig
from lurebot_sim.fish import BurstCoastParams
from lurebot_sim.runner.conditions import CONDITIONS
from lurebot_sim.tables import TableError, read_table

#: Defaults of the behaviour's ``[dli]`` keys: the dataclass's own (``frames_per_call`` None is written 0).
BEHAVIOUR_DEFAULTS = {f.name: (f.default if f.default is not None else 0)
                      for f in dataclasses.fields(BehaviourConfig) if f.name in BEHAVIOUR_KEYS}

KINDS = ("episodes", "sweep", "gap", "tracking_validation")
SWEEP_METHODS = ("grid", "random", "optuna", "nsga2")
#: Scores a sweep point produces (see :mod:`lurebot_sim.runner.scores`); the objective is one of them.
SWEEP_SCORES = ("lure_error_cm", "slip_rate_per_min", "physics_gap_h", "lure_jerk_rms")


class ConfigError(ValueError):
    """An experiment file is malformed; the message names the file, table and key."""


# --------------------------------------------------------------------------- field checks


@dataclass(frozen=True)
class Field:
    """One key of a table: its expected type, default (``REQUIRED`` if none) and a value check."""

    kind: type | tuple[type, ...]
    default: Any
    check: Callable[[Any], str | None] | None = None
    doc: str = ""


REQUIRED = object()


def _positive(v):
    return None if v > 0 and math.isfinite(v) else "must be a positive finite number"


def _positive_int(v):
    return None if v >= 1 else "must be an integer >= 1"


def _nonneg_int(v):
    return None if v >= 0 else "must be an integer >= 0"


def _one_of(options):
    def check(v):
        return None if v in options else f"must be one of {list(options)}"

    return check


def _look(v):
    if v == "":
        return None
    from lurebot_sim.perception.realism import look_names  # OpenCV: only when a look is named

    return None if v in look_names(512) else f"must be '' or one of {look_names(512)} (measured at the twin's 512 px)"


def _registered(v):
    return None if v in CONDITIONS else f"must be a registered condition, one of {list(CONDITIONS)}"


def _conditions_list(v):
    if not v:
        return "must name at least one condition"
    bad = [c for c in v if c not in CONDITIONS.ladder()]
    if bad:
        return f"not rung(s) of the ladder: {bad}; the rungs: {list(CONDITIONS.ladder())}"
    if len(set(v)) != len(v):
        return "lists a condition twice"
    return None


_EXPERIMENT = {
    "kind": Field(str, REQUIRED, _one_of(KINDS), "what the file runs"),
    "name": Field(str, None, None, "a name for outputs (default: the file's stem)"),
    "seed": Field(int, 0, _nonneg_int, "root seed; every episode's seed derives from it"),
    "description": Field(str, "", None, "free text"),
    "out": Field(str, None, None, "default output folder (relative to the working directory)"),
}

_CONDITION = {
    "name": Field(str, REQUIRED, _registered, "which condition (docs/runner.md, \"Conditions\")"),
    "episodes": Field(int, 4, _positive_int, "number of episodes"),
    "duration": Field((int, float), 60.0, _positive, "seconds of simulated time per episode"),
    "record_every": Field(int, 1, _positive_int, "keep one sample in N control steps (physics conditions)"),
    "chunk": Field((int, float), 600.0, _positive, "seconds of samples held in memory before they are written (long episodes)"),
    "lockstep": Field(int, 4, _positive_int, "DLI-BP episodes stepped side by side in one process, sharing batched DLI calls"),
}

_EXECUTION = {
    "executor": Field(str, "local", _one_of(("local", "dask", "ray")), "where episodes/points run"),
    "address": Field(str, "", None, "scheduler address for dask ('' = start a LocalCluster) or ray ('' = ray.init())"),
    "workers": Field(int, 0, _nonneg_int, "processes (local) or LocalCluster workers; 0 = all cores"),
    "progress": Field(bool, True, None, "show a progress bar"),
    "backend": Field(str, "single", _one_of(("single", "batch")), "how DLI-BP episodes step: 'single' (a twin "
                     "each, lockstep groups in threads) or 'batch' (many in one MuJoCo batch, controllers "
                     "vectorised; the same episodes bit for bit, docs/batch.md)"),
    "batch_episodes": Field(int, 32, _positive_int, "DLI-BP episodes per batch with backend = 'batch' (whole "
                            "lockstep groups: rounded up to a multiple of [condition] lockstep)"),
}

#: The runner's own keys of ``[dli]``; the others are the behaviour's (:data:`BEHAVIOUR_KEYS`, checked by
#: :meth:`BehaviourConfig.from_table`, defaults :data:`BEHAVIOUR_DEFAULTS`).
_DLI = {
    "weights": Field(str, "default", None, "'default' (shipped), a shipped name ('dli_virtual': trained on virtual fish) or a path to a .safetensors file"),
    "batch": Field(int, 64, _positive_int, "episodes stepped together for batched DLI inference (DLI-SP, DLI-ideal)"),
}

_PERCEPTION = {
    "camera_noise": Field(bool, False, None, "turn on the camera model's sensor noise"),
    "blur": Field(bool, False, None, "turn on motion blur"),
    "distortion": Field(bool, False, None, "turn on lens distortion"),
    "look": Field(str, "", _look, "top camera rendered with a look and realism profile measured on real footage "
                  "(e.g. fasttrack_14; '' = the plain twin)"),
}

_SWEEP = {
    "method": Field(str, "grid", _one_of(SWEEP_METHODS), "grid, random samples, Optuna's adaptive search, or "
                    "Optuna's NSGA-II over several objectives ([pareto])"),
    "n_points": Field(int, 0, _nonneg_int, "points to evaluate (random/optuna; grid: 0 = the whole grid)"),
    "objective": Field(str, "lure_error_cm", _one_of(SWEEP_SCORES), "score an adaptive search minimises and plots show"),
    "direction": Field(str, "minimize", _one_of(("minimize", "maximize")), "optimisation direction"),
    "reference_episodes": Field(int, 0, _nonneg_int, "DLI-ideal episodes for the physics-gap score (0 = same as [condition].episodes)"),
    "diverge_radius": Field((int, float), 0.40, _positive, "metres: a lure or robot farther than this from the centre marks the point unstable"),
}

def _objectives(v):
    if not v or not all(isinstance(x, str) for x in v):
        return f"must be a non-empty list of score names, from {list(SWEEP_SCORES)}"
    bad = [x for x in v if x not in SWEEP_SCORES]
    if bad:
        return f"unknown score(s) {bad}; the scores: {list(SWEEP_SCORES)}"
    if len(set(v)) != len(v) or len(v) < 2:
        return "must name at least two different scores"
    return None


def _population(v):
    return None if v >= 2 else "must be an integer >= 2"


#: ``[pareto]``: the objectives and the generation size of an NSGA-II sweep (``[sweep] method = "nsga2"``).
_PARETO = {
    "objectives": Field(list, ["physics_gap_h", "slip_rate_per_min", "lure_error_cm"], _objectives,
                        "scores minimised together (a Pareto front over them)"),
    "population": Field(int, 8, _population, "trials per NSGA-II generation"),
}

_GAP = {
    "conditions": Field(list, list(CONDITIONS.ladder()), _conditions_list, "rungs of the ladder to run"),
    "episodes": Field(int, 24, _positive_int, "episodes per condition (24 × 600 s: model and physics rungs resolve H 0.05)"),
    "duration": Field((int, float), 600.0, _positive, "seconds per episode"),
    "tracked_episodes": Field(int, 10, _positive_int, "episodes of the tracked condition (rendering is expensive; "
                              "10 × 300 s: perception and total rungs resolve H 0.10)"),
    "tracked_duration": Field((int, float), 300.0, _positive, "seconds per tracked episode"),
    "bootstrap": Field(int, 200, _positive_int, "bootstrap resamples for the errors"),
}

_GAP_QUICK = {k: v for k, v in _GAP.items() if k != "conditions"}

#: table -> {key -> Field}; ``None`` means a table checked by its own room's parser (:data:`ROOM_TABLES`).
SCHEMA: dict[str, dict[str, Field] | None] = {
    "experiment": _EXPERIMENT,
    "condition": _CONDITION,
    "execution": _EXECUTION,
    "dli": _DLI,
    "perception": _PERCEPTION,
    "sweep": _SWEEP,
    "gap": _GAP,
    "physics": None,
    "pid": None,
    "fish": None,
    "link": None,
    "controller": None,
    "pareto": _PARETO,
    "twin": {"preset": Field(str, REQUIRED, None, "a named twin preset (lurebot_sim/physics/presets)")},
}

#: Which tables each kind may hold (others are an error, so a sweep table in an
#: episodes file is not silently ignored).
ALLOWED_TABLES = {
    "episodes": {"experiment", "condition", "execution", "dli", "perception", "physics", "pid", "fish", "link", "twin",
                 "controller"},
    "sweep": {"experiment", "condition", "execution", "dli", "perception", "physics", "pid", "fish", "sweep", "link",
              "twin", "controller", "pareto"},
    "gap": {"experiment", "gap", "execution", "dli", "perception", "physics", "pid", "fish", "link", "twin",
            "controller"},
}

#: Tables that exist in a validated experiment only when its file has them (so that files without them keep
#: their settings, manifests and fingerprints): ``[link]`` (the closed loop's delays), ``[twin]`` (a preset) and
#: ``[controller]`` (the lure controller; absent: BOBI's PID of ``[pid]``), ``[pareto]`` (an NSGA-II sweep's
#: objectives; absent: its defaults).
OPTIONAL_TABLES = ("link", "twin", "controller", "pareto")


# --------------------------------------------------------------------------- the typed result


@dataclass
class Experiment:
    """A validated experiment file.

    ``tables`` holds every table with defaults filled in (``physics``, ``pid``
    and ``fish`` hold only what the file sets: they are overrides of their
    rooms' defaults). ``sweep_parameters`` maps a dotted name such as
    ``"pid.kp_v"`` to a list of values (grid) or a range ``{low, high, log}``.
    """

    kind: str
    name: str
    seed: int
    tables: dict[str, dict[str, Any]]
    source: str = "<dict>"
    sweep_parameters: dict[str, Any] = field(default_factory=dict)
    gap_quick: dict[str, Any] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, table: str) -> dict[str, Any]:
        return self.tables[table]

    def with_overrides(self, overrides: dict[str, Any], kind: str | None = None) -> "Experiment":
        """A validated copy with dotted overrides applied (``{"pid.kp_v": 1.2, "condition.episodes": 2}``).

        ``kind`` turns the copy into another kind of experiment (a sweep's base
        condition run as plain episodes); the copy is validated again, so an
        override that is out of range fails with the usual message.
        """
        raw = copy.deepcopy(self.raw)
        for dotted, value in overrides.items():
            table, _, key = dotted.partition(".")
            raw.setdefault(table, {})[key] = value
        if kind is not None and kind != self.kind:
            raw["experiment"]["kind"] = kind
            for table in list(raw):
                if table not in ALLOWED_TABLES.get(kind, raw):
                    del raw[table]
        return validate(raw, source=self.source, default_name=self.name)

    def fingerprint(self) -> str:
        """A short hash of everything that determines results (used to refuse resuming a changed sweep)."""
        blob = json.dumps({"kind": self.kind, "seed": self.seed, "tables": _drop_execution(self.tables),
                           "sweep_parameters": self.sweep_parameters}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable record of the validated config (goes into episode metadata)."""
        d = {"kind": self.kind, "name": self.name, "seed": self.seed, "source": self.source,
             "tables": copy.deepcopy(self.tables)}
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
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return validate(raw, source=str(path), default_name=path.stem)


def validate(raw: dict[str, Any], source: str = "<dict>", default_name: str = "experiment") -> Experiment:
    """Validate a parsed TOML mapping; raise :class:`ConfigError` naming the first bad field."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: the top level must be a table")
    where = lambda table, key=None: f"{source}: [{table}]" + (f" {key}" if key else "")  # noqa: E731
    if "experiment" not in raw:
        raise ConfigError(f"{source}: missing table [experiment] (with at least kind = one of {list(KINDS)})")
    if isinstance(raw["experiment"], dict) and raw["experiment"].get("kind") == "tracking_validation":
        # The perception room owns this file (all its tables) and validates it itself.
        e = raw["experiment"]
        return Experiment(kind="tracking_validation", name=str(e.get("name") or default_name),
                          seed=int(e.get("seed", 0)), tables={"experiment": dict(e)}, source=source, raw=raw)
    exp = _check_table(raw["experiment"], _EXPERIMENT, "experiment", where)
    kind = exp["kind"]
    allowed = ALLOWED_TABLES[kind]
    for table in raw:
        if table not in SCHEMA:
            raise ConfigError(f"{source}: unknown table [{table}]{_suggest(table, SCHEMA)}; "
                              f"a {kind!r} file may hold {sorted(allowed)}")
        if table not in allowed:
            raise ConfigError(f"{source}: table [{table}] does not belong in a {kind!r} file; "
                              f"it may hold {sorted(allowed)}")
    tables: dict[str, dict[str, Any]] = {"experiment": exp}
    params, quick = None, {}
    raw_in = raw
    if "twin" in raw:
        raw = _with_preset(raw, where)
    for table in sorted(allowed - {"experiment"}):
        schema = SCHEMA[table]
        if table in OPTIONAL_TABLES and not raw.get(table):
            continue
        value = raw.get(table, {})
        if schema is None:
            tables[table] = _check_free_table(value, table, where)
        elif table == "dli":
            tables[table] = _check_dli(value, where)
        elif table == "sweep":
            value = dict(value) if isinstance(value, dict) else value
            params = value.pop("parameters", None) if isinstance(value, dict) else None
            tables[table] = _check_table(value, schema, table, where)
        elif table == "gap":
            value = dict(value) if isinstance(value, dict) else value
            quick = value.pop("quick", {}) if isinstance(value, dict) else {}
            tables[table] = _check_table(value, schema, table, where)
        else:
            tables[table] = _check_table(value, schema, table, where)
    if kind in ("episodes", "sweep") and "condition" not in raw:
        raise ConfigError(f"{source}: missing table [condition] (with name = one of {list(CONDITIONS)})")
    exp["name"] = exp["name"] or default_name
    result = Experiment(kind=kind, name=exp["name"], seed=exp["seed"], tables=tables,
                        source=source, raw=raw_in)
    if kind == "sweep":
        if tables["condition"]["name"] not in CONDITIONS.twin():
            raise ConfigError(f"{where('condition', 'name')}: a sweep runs the twin, so the condition must be one of "
                              f"{list(CONDITIONS.twin())}; got {tables['condition']['name']!r}")
        result.sweep_parameters = _check_sweep_parameters(params, tables["sweep"]["method"], allowed, where)
        if "pareto" in tables and tables["sweep"]["method"] != "nsga2":
            raise ConfigError(f"{where('pareto')}: belongs to an NSGA-II sweep ([sweep] method = \"nsga2\"); "
                              f"the method is {tables['sweep']['method']!r}")
        if tables["sweep"]["method"] != "grid" and tables["sweep"]["n_points"] < 1:
            raise ConfigError(f"{where('sweep', 'n_points')}: a {tables['sweep']['method']} sweep needs n_points >= 1")
    if kind == "gap":
        result.gap_quick = _check_table(quick, _GAP_QUICK, "gap.quick", where, fill_defaults=False)
    check_room_tables(result)
    _check_controller_backend(result, where)
    return result


def _check_controller_backend(exp: Experiment, where) -> None:
    """The batch backend vectorises BOBI's PID only: another ``[controller]`` kind needs backend "single"."""
    from lurebot_sim.controllers.tracking import controller_kind

    kind = controller_kind(exp.tables.get("controller"))
    swept = [d for d in exp.sweep_parameters if d.startswith("controller.")]
    if (kind != "pid" or swept) and exp.tables.get("execution", {}).get("backend") == "batch":
        raise ConfigError(f"{where('execution', 'backend')}: the batch backend runs BOBI's PID only; "
                          f"[controller] kind = {kind!r}{' (swept)' if swept else ''} runs with backend = \"single\"")


def _with_preset(raw, where):
    """``raw`` with the ``[twin] preset``'s ``[physics]`` and ``[link]`` values under the file's own (the file wins)."""
    twin = _check_table(raw["twin"], SCHEMA["twin"], "twin", where)
    from lurebot_sim.physics.twin_presets import PresetError, load_preset

    try:
        preset = load_preset(twin["preset"])
    except PresetError as exc:
        raise ConfigError(f"{where('twin', 'preset')}: {exc}") from None
    out = dict(raw)
    for table in ("physics", "link"):
        own = raw.get(table, {})
        if not isinstance(own, dict):
            raise ConfigError(f"{where(table)}: must be a table; got {type(own).__name__} {own!r}")
        merged = {**preset[table], **own}
        if merged:
            out[table] = merged
    return out


def _check_dli(value, where):
    if not isinstance(value, dict):
        raise ConfigError(f"{where('dli')}: must be a table; got {type(value).__name__} {value!r}")
    known = {**_DLI, **BEHAVIOUR_KEYS}
    for key in value:
        if key not in known:
            raise ConfigError(f"{where('dli', key)}: unknown key{_suggest(key, known)}; known keys: {sorted(known)}")
    out = _check_table({k: v for k, v in value.items() if k in _DLI}, _DLI, "dli", where)
    out.update(copy.deepcopy(BEHAVIOUR_DEFAULTS))
    try:
        out.update(read_table({k: v for k, v in value.items() if k in BEHAVIOUR_KEYS}, BEHAVIOUR_KEYS))
    except TableError as exc:
        raise ConfigError(f"{where('dli')} {exc}") from None
    return out


def _check_table(value, schema, table, where, fill_defaults=True):
    if not isinstance(value, dict):
        raise ConfigError(f"{where(table)}: must be a table; got {type(value).__name__} {value!r}")
    for key in value:
        if key not in schema:
            raise ConfigError(f"{where(table, key)}: unknown key{_suggest(key, schema)}; known keys: {sorted(schema)}")
    out = {}
    for key, f in schema.items():
        if key not in value:
            if f.default is REQUIRED:
                raise ConfigError(f"{where(table, key)}: required key is missing ({f.doc})")
            if fill_defaults:
                out[key] = copy.deepcopy(f.default)
            continue
        v = value[key]
        out[key] = _check_value(v, f, where(table, key))
    return out


def _check_value(v, f: Field, loc: str):
    kinds = f.kind if isinstance(f.kind, tuple) else (f.kind,)
    # bool is an int in Python; a `true` where a number belongs is an error, not 1.
    if isinstance(v, bool) and bool not in kinds:
        raise ConfigError(f"{loc}: must be {_kind_name(kinds)}; got {v!r}")
    if not isinstance(v, kinds):
        raise ConfigError(f"{loc}: must be {_kind_name(kinds)}; got {type(v).__name__} {v!r}")
    if float in kinds and isinstance(v, int):
        v = float(v)
    if f.check is not None:
        msg = f.check(v)
        if msg:
            raise ConfigError(f"{loc}: {msg}; got {v!r}")
    return v


def _kind_name(kinds):
    names = {int: "an integer", float: "a number", str: "a string", bool: "true or false", list: "a list"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def _check_free_table(value, table, where):
    if not isinstance(value, dict):
        raise ConfigError(f"{where(table)}: must be a table; got {type(value).__name__} {value!r}")
    for key, v in value.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, str, list)):
            if not isinstance(v, bool):
                raise ConfigError(f"{where(table, key)}: must be a number, string, boolean or list; got {v!r}")
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"{where(table, key)}: must be finite; got {v!r}")
    return dict(value)


def _check_sweep_parameters(params, method, allowed, where):
    loc = where("sweep.parameters")
    if not params:
        raise ConfigError(f"{loc}: a sweep needs at least one parameter, e.g. \"pid.kp_v\" = [0.5, 1.0]")
    if not isinstance(params, dict):
        raise ConfigError(f"{loc}: must be a table; got {params!r}")
    out = {}
    for name, spec in params.items():
        table, dot, key = name.partition(".")
        if not dot or not key:
            raise ConfigError(f"{loc} {name!r}: a parameter is written table.key, e.g. \"pid.kp_v\"")
        if table not in allowed or table in ("experiment", "sweep", "execution"):
            raise ConfigError(f"{loc} {name!r}: table {table!r} cannot be swept; sweepable: physics, pid, dli, fish, condition")
        keys = {**_DLI, **BEHAVIOUR_KEYS} if table == "dli" else SCHEMA.get(table)
        if keys is not None and key not in keys:
            raise ConfigError(f"{loc} {name!r}: unknown key {key!r} of [{table}]{_suggest(key, keys)}")
        if isinstance(spec, list):
            if not spec:
                raise ConfigError(f"{loc} {name!r}: empty list of values")
            if method == "optuna" and not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in spec):
                pass  # categorical choices are fine for Optuna too
            out[name] = list(spec)
        elif isinstance(spec, dict):
            unknown = set(spec) - {"low", "high", "log"}
            if unknown:
                raise ConfigError(f"{loc} {name!r}: unknown key(s) {sorted(unknown)} in a range; use low, high, log")
            if method == "grid":
                raise ConfigError(f"{loc} {name!r}: a grid sweep needs a list of values, not a range {spec!r}")
            try:
                low, high = float(spec["low"]), float(spec["high"])
            except KeyError as exc:
                raise ConfigError(f"{loc} {name!r}: a range needs {exc.args[0]!r}") from None
            except (TypeError, ValueError):
                raise ConfigError(f"{loc} {name!r}: low and high must be numbers; got {spec!r}") from None
            log = spec.get("log", False)
            if not isinstance(log, bool):
                raise ConfigError(f"{loc} {name!r}: log must be true or false; got {log!r}")
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ConfigError(f"{loc} {name!r}: need finite low < high; got low={low}, high={high}")
            if log and low <= 0:
                raise ConfigError(f"{loc} {name!r}: a log range needs low > 0; got low={low}")
            out[name] = {"low": low, "high": high, "log": log}
        else:
            raise ConfigError(f"{loc} {name!r}: give a list of values or a range {{low, high, log}}; got {spec!r}")
    return out


def _suggest(word, options):
    close = difflib.get_close_matches(word, list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


# --------------------------------------------------------------------------- the rooms' own tables


def _physics_table(table):
    from lurebot_sim.physics.scene import read_physics_table  # the model's parameter table (MuJoCo)

    return read_physics_table(table)


def _controller_table(table):
    from lurebot_sim.controllers.tracking import check_table  # the lure controllers' own bounds

    return check_table(table)


#: table -> the room's parser, which raises :class:`~lurebot_sim.tables.TableError` naming the bad key.
ROOM_TABLES: dict[str, Callable[[dict], Any]] = {
    "physics": _physics_table,
    "controller": _controller_table,
    "pid": PIDConfig.from_table,
    "dli": lambda t: BehaviourConfig.from_table({k: v for k, v in t.items() if k in BEHAVIOUR_KEYS}),
    "fish": BurstCoastParams.from_table,
    "link": lambda t: LinkConfig.from_table(t),
}


def check_room_tables(exp: Experiment) -> None:
    """Check ``[physics]``, ``[pid]``, ``[dli]`` and ``[fish]`` with their rooms' parsers, and every swept value.

    Raises :class:`ConfigError` naming the file, the table, the key and the value.
    """
    for table, parse in ROOM_TABLES.items():
        if table not in exp.tables and not any(d.startswith(table + ".") for d in exp.sweep_parameters):
            continue
        base = exp.tables.get(table, {})
        _parse(parse, base, f"{exp.source}: [{table}]")
        for dotted, spec in exp.sweep_parameters.items():
            t, _, key = dotted.partition(".")
            if t != table:
                continue
            for v in (spec if isinstance(spec, list) else [spec["low"], spec["high"]]):
                _parse(parse, {**base, key: v}, f"{exp.source}: [sweep.parameters] {dotted!r} = {v!r}: [{table}]")
    for dotted, spec in exp.sweep_parameters.items():
        t, _, key = dotted.partition(".")
        fields = SCHEMA.get(t)
        if fields is not None and key in fields:
            for v in (spec if isinstance(spec, list) else [spec["low"], spec["high"]]):
                _check_value(v, fields[key], f"{exp.source}: [sweep.parameters] {dotted!r} = {v!r}: [{t}] {key}")


def _parse(parse, table, where):
    try:
        parse(table)
    except TableError as exc:
        raise ConfigError(f"{where} {exc}") from None
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        for prefix in ("[fish]: ", "[fish] "):  # the fish room's parser names its table itself
            msg = msg.removeprefix(prefix)
        raise ConfigError(f"{where} {msg}") from None
