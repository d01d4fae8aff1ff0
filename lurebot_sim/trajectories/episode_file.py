"""The episode file: one Parquet file per episode, readable with any Parquet reader.

Layout (format ``lurebot-sim-episode``, version 1):

* one row per sample; column ``t`` (seconds), then for every agent ``<agent>/x``
  and ``<agent>/y`` (metres, tank centre at the origin, NaN = missing), and
  ``<agent>/yaw`` (radians) when the body yaw is known; per-sample diagnostics as
  ``extra/<key>`` (a multi-column diagnostic as ``extra/<key>/<i>``);
* a JSON record in the file's key-value metadata under ``lurebot_sim.episode``:
  format and version, agents, roles, dt, t0, units, frame rate, the extra keys with
  their shapes, and the episode's metadata (condition, config, seed, package
  versions, ``counts`` of every fallback).

Writing is atomic: data go to a hidden ``.<name>.partial`` file beside the target,
renamed onto the target only when the file is complete, so a crash never leaves a
file that looks whole. :class:`EpisodeWriter` streams row groups, so an episode of
any length never sits whole in memory. Every data page carries a CRC32 (Parquet's
page checksum), verified on reading, so a file damaged in the middle is refused,
never read as other numbers; a damaged or truncated file raises ``ValueError``
naming the file and what is wrong (:func:`episode_problem`).
"""

from __future__ import annotations

import functools

import json
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lurebot_sim.trajectories.core import ROLES, Trajectories

FORMAT = "lurebot-sim-episode"
FORMAT_VERSION = 1
META_KEY = "lurebot_sim.episode"
SUFFIX = ".parquet"
UNITS = {"t": "s", "x": "m", "y": "m", "yaw": "rad", "dt": "s"}


def package_versions() -> dict[str, str]:
    """Versions of the packages that shape the numbers in an episode (those installed)."""
    return dict(_package_versions())


@functools.cache
def _package_versions() -> tuple[tuple[str, str], ...]:
    import importlib.metadata as md
    import platform

    out = {"python": platform.python_version()}
    for name in ("lurebot-sim", "numpy", "scipy", "mujoco", "dm-control", "torch", "opencv-python-headless", "pyarrow"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            pass
    return tuple(out.items())


def _jsonable(obj: Any) -> Any:
    """Metadata as plain JSON types; numpy scalars/arrays become numbers/lists."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    raise TypeError(f"metadata value {obj!r} of type {type(obj).__name__} is not JSON-serialisable")


def _partial_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.partial")


class EpisodeWriter:
    """Streams one episode to ``path`` in chunks of samples.

    Parameters
    ----------
    path : target file (``.parquet`` is appended when missing).
    agents : agent names, in the order of the positions' second axis.
    dt : sample spacing in seconds.
    roles : agent name -> role (see :data:`lurebot_sim.trajectories.ROLES`).
    metadata : JSON-serialisable record (condition, config, seed, ...); package
        versions and units are added. Completed by :meth:`close`.
    t0 : time of the first sample.
    yaw : whether yaw columns are written (then every chunk must carry yaw).
    extra : name -> per-sample trailing shape (``()`` for a scalar) of the
        diagnostics every chunk carries.
    row_group : samples buffered before a row group is flushed to disk.

    Examples
    --------
    >>> w = EpisodeWriter(path, ["fish0", "lure"], 1 / 30, {"fish0": "fish", "lure": "lure"}, {"seed": 3})
    >>> w.append(positions_chunk)            # (k, 2, 2) metres
    >>> w.close({"counts": {"pid_clip": 12}})  # merged into metadata
    """

    def __init__(self, path, agents: Iterable[str], dt: float, roles: Mapping[str, str] | None = None,
                 metadata: Mapping[str, Any] | None = None, *, t0: float = 0.0, yaw: bool = False,
                 extra: Mapping[str, tuple[int, ...]] | None = None, row_group: int = 65536):
        path = Path(path)
        if path.suffix != SUFFIX:
            path = path.with_name(path.name + SUFFIX)
        self.path = path
        self.agents = tuple(str(a) for a in agents)
        if not self.agents or len(set(self.agents)) != len(self.agents):
            raise ValueError(f"agents must be non-empty and unique; got {self.agents}")
        for a in self.agents:
            if "/" in a:
                raise ValueError(f"agent name {a!r} must not contain '/' (it separates column names)")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds; got {dt!r}")
        self.dt = float(dt)
        self.t0 = float(t0)
        self.roles = dict(roles or {})
        for name, role in self.roles.items():
            if name not in self.agents:
                raise ValueError(f"role given for unknown agent {name!r}; agents are {self.agents}")
            if role not in ROLES:
                raise ValueError(f"role of {name!r} must be one of {ROLES}; got {role!r}")
        self.metadata = _jsonable(dict(metadata or {}))
        self.has_yaw = bool(yaw)
        self.extra_shapes = {str(k): tuple(int(s) for s in v) for k, v in (extra or {}).items()}
        self.row_group = int(row_group)
        if self.row_group < 1:
            raise ValueError(f"row_group must be >= 1; got {row_group!r}")

        fields = [pa.field("t", pa.float64())]
        for a in self.agents:
            fields += [pa.field(f"{a}/x", pa.float64()), pa.field(f"{a}/y", pa.float64())]
            if self.has_yaw:
                fields.append(pa.field(f"{a}/yaw", pa.float64()))
        self._extra_cols: dict[str, list[str]] = {}
        for k, shape in self.extra_shapes.items():
            width = int(np.prod(shape)) if shape else 1
            cols = [f"extra/{k}"] if not shape else [f"extra/{k}/{i}" for i in range(width)]
            self._extra_cols[k] = cols
            fields += [pa.field(c, pa.float64()) for c in cols]
        self.schema = pa.schema(fields)

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._partial = _partial_path(self.path)
        self._writer = pq.ParquetWriter(self._partial, self.schema, compression="zstd", write_page_checksum=True)
        # Columns are buffered as numpy arrays and become one Arrow table per row group, so even
        # sample-by-sample appends stay cheap.
        self._buf: dict[str, list[np.ndarray]] = {f.name: [] for f in fields}
        self._buffered = 0
        self.n_samples = 0
        self._closed = False

    def append(self, positions_chunk, yaw_chunk=None, extra_chunk: Mapping[str, Any] | None = None) -> None:
        """Add ``k`` samples: positions (k, N, 2) metres; yaw (k, N); extra name -> (k, ...)."""
        if self._closed:
            raise RuntimeError(f"EpisodeWriter for {self.path} is closed")
        pos = np.asarray(positions_chunk, dtype=float)
        n = len(self.agents)
        if pos.ndim == 2 and pos.shape == (n, 2):
            pos = pos[None]
        if pos.ndim != 3 or pos.shape[1:] != (n, 2):
            raise ValueError(f"positions chunk must have shape (k, {n}, 2); got {pos.shape}")
        k = pos.shape[0]
        cols: dict[str, np.ndarray] = {"t": self.t0 + self.dt * np.arange(self.n_samples, self.n_samples + k)}
        if self.has_yaw:
            if yaw_chunk is None:
                raise ValueError("this writer was opened with yaw=True; every chunk needs yaw_chunk")
            yaw = np.asarray(yaw_chunk, dtype=float).reshape(k, n) if np.size(yaw_chunk) == k * n else None
            if yaw is None:
                raise ValueError(f"yaw chunk must have shape ({k}, {n}); got {np.shape(yaw_chunk)}")
        elif yaw_chunk is not None:
            raise ValueError("yaw_chunk given but the writer was opened with yaw=False")
        for j, a in enumerate(self.agents):
            cols[f"{a}/x"] = pos[:, j, 0]
            cols[f"{a}/y"] = pos[:, j, 1]
            if self.has_yaw:
                cols[f"{a}/yaw"] = yaw[:, j]
        extra_chunk = dict(extra_chunk or {})
        unknown = set(extra_chunk) - set(self.extra_shapes)
        if unknown:
            raise ValueError(f"extra keys {sorted(unknown)} were not declared when the writer was opened "
                             f"(declared: {sorted(self.extra_shapes)})")
        for key, shape in self.extra_shapes.items():
            if key not in extra_chunk:
                raise ValueError(f"extra chunk lacks declared key {key!r}")
            arr = np.asarray(extra_chunk[key], dtype=float)
            if arr.shape != (k, *shape):
                raise ValueError(f"extra[{key!r}] chunk must have shape {(k, *shape)}; got {arr.shape}")
            flat = arr.reshape(k, -1)
            for i, c in enumerate(self._extra_cols[key]):
                cols[c] = flat[:, i]
        for name, arr in cols.items():
            self._buf[name].append(np.array(arr, dtype=float, copy=True))
        self._buffered += k
        self.n_samples += k
        if self._buffered >= self.row_group:
            self._flush()

    def _flush(self) -> None:
        if self._buffered:
            table = pa.table({name: np.concatenate(parts) for name, parts in self._buf.items()}, schema=self.schema)
            self._writer.write_table(table, row_group_size=self._buffered)
            for parts in self._buf.values():
                parts.clear()
            self._buffered = 0

    def _record(self) -> dict:
        md = dict(self.metadata)
        md.setdefault("counts", {})
        md.setdefault("versions", package_versions())
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "agents": list(self.agents),
            "roles": self.roles,
            "dt": self.dt,
            "t0": self.t0,
            "frame_rate": 1.0 / self.dt,
            "n_samples": self.n_samples,
            "units": UNITS,
            "yaw": self.has_yaw,
            "extra": {k: list(v) for k, v in self.extra_shapes.items()},
            "metadata": md,
        }

    def close(self, final_metadata_update: Mapping[str, Any] | None = None) -> Path:
        """Finish the file and move it onto ``path``; ``final_metadata_update`` is merged into the metadata
        (``counts`` merged key by key). Returns the path written."""
        if self._closed:
            return self.path
        if final_metadata_update:
            upd = _jsonable(dict(final_metadata_update))
            counts = upd.pop("counts", None)
            self.metadata.update(upd)
            if counts is not None:
                self.metadata.setdefault("counts", {}).update(counts)
        self._flush()
        self._writer.add_key_value_metadata({META_KEY: json.dumps(self._record(), allow_nan=True)})
        self._writer.close()
        self._closed = True
        os.replace(self._partial, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the partial file (after an error); nothing appears at ``path``."""
        if not self._closed:
            self._closed = True
            try:
                self._writer.close()
            finally:
                self._partial.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def _damaged_column(pf, group: int) -> str:
    for name in pf.schema_arrow.names:
        try:
            pf.read_row_group(group, columns=[name])
        except Exception:
            return f"column {name!r}: "
    return ""


def write_trajectories(path, traj: Trajectories, metadata_update: Mapping[str, Any] | None = None) -> Path:
    """Write one episode to ``path`` (Parquet, format above), atomically. Returns the path written."""
    if not isinstance(traj, Trajectories):
        raise TypeError(f"write_trajectories needs a Trajectories; got {type(traj).__name__}")
    extra_shapes = {k: tuple(v.shape[1:]) for k, v in traj.extra.items()}
    w = EpisodeWriter(path, traj.agents, traj.dt, traj.roles, traj.metadata, t0=traj.t0,
                      yaw=traj.yaw is not None, extra=extra_shapes)
    try:
        step = w.row_group
        for s in range(0, max(traj.n_samples, 1), step):
            e = min(s + step, traj.n_samples)
            if e <= s:
                break
            w.append(traj.positions[s:e], None if traj.yaw is None else traj.yaw[s:e],
                     {k: v[s:e] for k, v in traj.extra.items()})
        return w.close(metadata_update)
    except BaseException:
        w.abort()
        raise


_MAGIC = b"PAR1"


def _open(path: Path):
    """(ParquetFile, episode record) of ``path``, or ValueError saying what is wrong with it (footer only)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(4)
            fh.seek(max(0, size - 4))
            tail = fh.read(4)
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc.strerror or exc})") from exc
    if size == 0:
        raise ValueError(f"{path}: empty file (0 bytes)")
    if head != _MAGIC:
        raise ValueError(f"{path}: not a Parquet file (it does not start with {_MAGIC!r})")
    if tail != _MAGIC:
        raise ValueError(f"{path}: truncated or damaged at the end: no Parquet footer in its last bytes "
                         f"({size} bytes; an episode file is written whole or not at all, so this one was cut "
                         "or overwritten after it was written)")
    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)
    except Exception as exc:
        raise ValueError(f"{path}: damaged Parquet footer ({exc})") from exc
    raw = (pf.metadata.metadata or {}).get(META_KEY.encode())
    if raw is None:
        raise ValueError(f"{path}: a Parquet file without the {META_KEY!r} record; not a lurebot-sim episode")
    try:
        rec = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: damaged episode record ({exc})") from exc
    if not isinstance(rec, dict) or rec.get("format") != FORMAT:
        raise ValueError(f"{path}: format {rec.get('format') if isinstance(rec, dict) else rec!r}, "
                         f"expected {FORMAT!r}")
    if int(rec.get("version", -1)) > FORMAT_VERSION:
        raise ValueError(f"{path}: episode format version {rec['version']} is newer than this reader ({FORMAT_VERSION})")
    return pf, rec


def episode_problem(path) -> str | None:
    """What makes ``path`` not a readable episode file (footer and record only; ``None``: it looks whole).

    The message names the file: ``"run/ep0.parquet: truncated or damaged at the end: ..."``.
    Damage inside the data is found by :func:`read_episode` (page checksums).
    """
    try:
        _open(Path(path))
    except ValueError as exc:
        return str(exc)
    return None


def is_episode_file(path) -> bool:
    """Whether ``path`` is a Parquet file carrying this project's episode record."""
    return episode_problem(path) is None


def read_episode(path) -> Trajectories:
    """Read an episode file written by :class:`EpisodeWriter` / :func:`write_trajectories`.

    A truncated or damaged file raises ``ValueError`` naming the file and the damage (for a
    damaged data page: its row group and column).
    """
    path = Path(path)
    pf, rec = _open(path)
    parts = []
    for g in range(pf.num_row_groups):
        try:
            parts.append(pf.read_row_group(g))
        except Exception as exc:
            raise ValueError(f"{path}: damaged data in row group {g} of {pf.num_row_groups} "
                             f"({_damaged_column(pf, g)}{exc}); the file is corrupt and cannot be read") from exc
    table = pa.concat_tables(parts) if parts else pf.schema_arrow.empty_table()
    agents = rec["agents"]
    t = len(table)
    if t != rec.get("n_samples", t):
        raise ValueError(f"{path}: {t} rows but the record says {rec['n_samples']} samples")

    def col(name):
        try:
            return table.column(name).to_numpy(zero_copy_only=False).astype(float)
        except KeyError:
            raise ValueError(f"{path}: column {name!r} missing") from None

    pos = np.empty((t, len(agents), 2))
    for j, a in enumerate(agents):
        pos[:, j, 0] = col(f"{a}/x")
        pos[:, j, 1] = col(f"{a}/y")
    yaw = np.stack([col(f"{a}/yaw") for a in agents], axis=1) if rec.get("yaw") else None
    extra = {}
    for k, shape in rec.get("extra", {}).items():
        if not shape:
            extra[k] = col(f"extra/{k}")
        else:
            width = int(np.prod(shape))
            extra[k] = np.stack([col(f"extra/{k}/{i}") for i in range(width)], axis=1).reshape(t, *shape)
    md = rec.get("metadata", {})
    md.setdefault("source", {"format": FORMAT, "path": str(path)})
    return Trajectories(positions=pos, dt=rec["dt"], agents=tuple(agents), yaw=yaw, roles=rec.get("roles", {}),
                        t0=rec.get("t0", 0.0), extra=extra, metadata=md)
