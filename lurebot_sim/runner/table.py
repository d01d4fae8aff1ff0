"""The sweep's results table: one CSV row per finished point, written so that a kill never loses or corrupts one.

Each row is written with a single ``write`` of a whole line, then flushed and
fsynced before the point counts as finished. A process killed mid-write can
leave at most one partial last line; :meth:`ResultsTable.open` drops it (and
counts it) and the point it belonged to is simply run again. A sidecar JSON
file records the sweep's fingerprint so that a changed config cannot be
resumed into the old table by accident.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any


def param_column(name: str) -> str:
    """The table's column of sweep parameter ``name``."""
    return "param:" + name


class ResumeMismatch(RuntimeError):
    """The table on disk belongs to a different sweep (another config or other columns)."""


class ResultsTable:
    """Append-only CSV of sweep points keyed by ``point_id``."""

    def __init__(self, path: str | Path, columns: list[str], fingerprint: str):
        self.path = Path(path)
        self.meta_path = self.path.with_suffix(".json")
        self.columns = list(columns)
        self.fingerprint = fingerprint
        self.rows: list[dict[str, Any]] = []
        self.dropped_partial_lines = 0
        self._f = None

    # ------------------------------------------------------------------ opening and resuming
    def open(self) -> "ResultsTable":
        """Open for appending; if the file exists, load its finished rows (resume)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            self._load_existing()
        else:
            with open(self.meta_path, "w") as f:
                json.dump({"fingerprint": self.fingerprint, "columns": self.columns}, f, indent=1)
            with open(self.path, "w", newline="") as f:
                f.write(_line(self.columns))
                f.flush()
                os.fsync(f.fileno())
        self._f = open(self.path, "a", newline="")
        return self

    def _load_existing(self):
        if self.meta_path.exists():
            meta = json.loads(self.meta_path.read_text())
            if meta.get("fingerprint") != self.fingerprint:
                raise ResumeMismatch(
                    f"{self.path} was written by a different sweep (fingerprint {meta.get('fingerprint')}, this config "
                    f"{self.fingerprint}); use another --out folder or pass --fresh to start over")
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            # A row cut off by a kill: drop it so the file is whole again; its point reruns.
            cut = data.rfind(b"\n") + 1
            with open(self.path, "r+b") as f:
                f.truncate(cut)
            data = data[:cut]
            self.dropped_partial_lines += 1
        reader = csv.DictReader(io.StringIO(data.decode()))
        if reader.fieldnames is None:
            with open(self.path, "w", newline="") as f:
                f.write(_line(self.columns))
            return
        if list(reader.fieldnames) != self.columns:
            raise ResumeMismatch(f"{self.path} has columns {reader.fieldnames}, this sweep writes {self.columns}")
        self.rows = [_parse_row(r) for r in reader]

    @property
    def done_ids(self) -> set[str]:
        return {r["point_id"] for r in self.rows}

    # ------------------------------------------------------------------ writing
    def append(self, row: dict[str, Any]) -> None:
        unknown = set(row) - set(self.columns)
        if unknown:
            raise KeyError(f"row has columns not in the table: {sorted(unknown)}")
        if row["point_id"] in self.done_ids:
            raise ValueError(f"point {row['point_id']!r} is already in {self.path}")
        self._f.write(_line([_fmt(row.get(c)) for c in self.columns]))
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows.append(_parse_row({c: _fmt(row.get(c)) for c in self.columns}))

    def remove(self, point_ids: set[str]) -> int:
        """Drop the rows of ``point_ids`` (to run those points again); the file is rewritten whole, atomically."""
        keep = [r for r in self.rows if r["point_id"] not in point_ids]
        n = len(self.rows) - len(keep)
        if not n:
            return 0
        reopen = self._f is not None
        self.close()
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        with open(tmp, "w", newline="") as f:
            f.write(_line(self.columns))
            for r in keep:
                f.write(_line([_fmt(r.get(c)) for c in self.columns]))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        self.rows = keep
        if reopen:
            self._f = open(self.path, "a", newline="")
        return n

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ export
    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(self.rows, columns=self.columns)

    def write_parquet(self, path: str | Path | None = None) -> Path:
        """The same table as Parquet (rewritten whole from the CSV, which stays the source of truth)."""
        path = Path(path) if path else self.path.with_suffix(".parquet")
        tmp = path.with_suffix(".parquet.tmp")
        self.to_pandas().to_parquet(tmp, index=False)
        os.replace(tmp, path)
        return path


def _line(values) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # round-trips exactly, so a resumed table equals an uninterrupted one
    return str(v)


def _parse_row(r: dict[str, str]) -> dict[str, Any]:
    out = {}
    for k, v in r.items():
        out[k] = _parse(v)
    return out


def _parse(v: str):
    if v == "":
        return None
    if v in ("true", "false"):
        return v == "true"
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v
