"""Numeric text tables (plain or gzip) as the trackers and loggers write them: one parser for every text importer.

Rows are whitespace- or comma-separated numbers; ``#`` starts a comment line; a header is either a
known number of lines or, when not given, the leading lines that are not numbers (counted as
``header_lines_skipped``). A malformed row (a non-numeric field, a wrong number of columns) raises
with its line number, or with ``bad_rows="missing"`` becomes a row of NaN, counted as
``bad_rows_marked_missing``.
"""

from __future__ import annotations

import gzip
import io
import zlib
from pathlib import Path

import numpy as np


class DamagedFileError(ValueError):
    """A recording that cannot be read to its end (a truncated or corrupt gzip, a cut-off file).

    A ``ValueError``, so callers that catch bad input catch it; its message names the
    file. Folder readers leave such a file out with a warning instead of failing.
    """


def read_text(path: Path) -> str:
    """The whole text of ``path`` (gunzipped when gzip), or :class:`DamagedFileError` naming it."""
    path = Path(path)
    try:
        with open_text(path) as f:
            return f.read()
    except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise DamagedFileError(f"{path}: damaged or truncated gzip file ({exc}); the recording cannot be read "
                               "to its end: copy it again from its source") from None


def open_text(path: Path) -> io.TextIOBase:
    """A text stream of ``path``, transparently gunzipped when the file starts with gzip's magic bytes."""
    with open(path, "rb") as f:
        magic = f.read(2)
    if magic == b"\x1f\x8b":
        return io.TextIOWrapper(gzip.open(path, "rb"), errors="replace")
    return open(path, "r", errors="replace")


def _numbers(s: str, delimiter: str | None) -> list[float]:
    return [float(x) for x in (s.split(delimiter) if delimiter else s.split())]


def parse_numeric_table(path: Path, *, delimiter: str | None = None, skip_header: int | None = None,
                        bad_rows: str = "raise", counts: dict | None = None) -> np.ndarray:
    """The numeric table of ``path`` as a 2-D float array (missing = NaN).

    ``delimiter``: None (whitespace), ``","``, or ``"any"`` (whitespace and commas alike).
    ``skip_header``: lines skipped first; None skips and counts the leading non-numeric lines.
    """
    if bad_rows not in ("raise", "missing"):
        raise ValueError(f"bad_rows must be 'raise' or 'missing'; got {bad_rows!r}")
    counts = {} if counts is None else counts
    text = read_text(Path(path))
    if "\x00" in text:
        raise ValueError(f"{path}: not a text file (it holds NUL bytes)")
    if delimiter == "any":
        text, delimiter = text.replace(",", " "), None
    lines = text.splitlines()
    if skip_header is None:
        skip_header = 0
        for line in lines:
            s = line.strip()
            if not s or s.startswith("#"):
                skip_header += 1
                continue
            try:
                _numbers(s, delimiter)
                break
            except ValueError:
                skip_header += 1
                counts["header_lines_skipped"] = counts.get("header_lines_skipped", 0) + 1
    body = lines[skip_header:]
    if not any(line.strip() and not line.strip().startswith("#") for line in body):
        raise ValueError(f"{path}: no numeric rows")
    try:  # the fast path: a clean table
        return np.loadtxt(io.StringIO("\n".join(body)), delimiter=delimiter, ndmin=2, comments="#")
    except ValueError:
        pass
    width = None
    rows: list[list[float] | None] = []
    for lineno, line in enumerate(body, start=skip_header + 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = s.split(delimiter) if delimiter else s.split()
        try:
            vals = [float(x) for x in fields]
        except ValueError:
            vals, why = None, f"non-numeric field in {fields!r}"
        else:
            if width is None:
                width = len(vals)
            if len(vals) != width:
                vals, why = None, f"{len(vals)} columns where the first data row has {width}"
        if vals is None:
            if bad_rows == "raise":
                raise ValueError(f"{path}:{lineno}: malformed row ({why}); pass bad_rows='missing' to mark such rows missing")
            counts["bad_rows_marked_missing"] = counts.get("bad_rows_marked_missing", 0) + 1
        rows.append(vals)
    if width is None:
        raise ValueError(f"{path}: no numeric rows")
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        if r is not None:
            out[i] = r
    return out
