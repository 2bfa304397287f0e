"""Recording tables on disk: CSV or Parquet, one row per sample, and the header embedded in them.

Formats (the suffix decides, ``.csv`` or ``.parquet``, in any case):

- CSV (UTF-8, a byte-order mark allowed): the leading lines that start with ``#`` are the
  embedded header (:mod:`.header`), each with the ``#`` and one following space stripped; the
  first other non-blank line holds the column names (spaces after the commas ignored); every
  further line is a data row. Cells are read as text and converted with Python's ``float``, so
  a value written with ``repr`` (shortest round trip) reads back bit for bit.
- Parquet: the columns of the file; the embedded header is the UTF-8 text under the key
  ``ctma.header`` of the schema's key-value metadata.

Rows are numbered from 1, the first data row (the header and column-name lines do not count):
every message about a cell names the file, the column and that row, ``rec.csv: column 'tau_12',
row 17: NaN``.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..scenario.loader import read_text
from .units import RecordingError

__all__ = ["HEADER_KEY", "SUFFIXES", "Table", "increasing", "read_table", "write_table"]

HEADER_KEY = b"ctma.header"
SUFFIXES = (".csv", ".parquet")
_SHOWN_COLUMNS = 12


@dataclass(frozen=True, eq=False)
class Table:
    """One table as read: its label (the path as given), columns and embedded header text."""

    source: str
    frame: pd.DataFrame
    header_text: str | None

    @property
    def rows(self) -> int:
        return len(self.frame)

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(str(c) for c in self.frame.columns)

    def has(self, name: str) -> bool:
        return name in self.frame.columns

    def missing(self, name: str, key: str) -> RecordingError:
        """The error for a column ``name`` (header key ``key``) this table does not have."""
        shown = ", ".join(self.columns[:_SHOWN_COLUMNS]) + (", ..." if len(self.columns) > _SHOWN_COLUMNS else "")
        return RecordingError(f"{self.source}: no column {name!r} (columns: {shown}): "
                              f"set header key {key} to the column's name")

    def numbers(self, name: str, key: str) -> np.ndarray:
        """Column ``name`` (header key ``key``) as finite floats (N,), or a :class:`RecordingError`
        naming the file, the column and the first bad row (text, an empty cell, NaN, inf)."""
        if not self.has(name):
            raise self.missing(name, key)
        series = self.frame[name]
        values = series.to_numpy()
        try:
            out = values.astype(float)
        except (TypeError, ValueError):
            out = None
        if out is None:
            for row, cell in enumerate(values, start=1):
                try:
                    float(cell)
                except (TypeError, ValueError):
                    what = "empty cell" if cell is None or str(cell).strip() == "" else f"{cell!r} is not a number"
                    raise RecordingError(f"{self.source}: column {name!r}, row {row}: {what}") from None
        bad = np.flatnonzero(~np.isfinite(out))
        if bad.size:
            value = out[bad[0]]
            what = "NaN" if np.isnan(value) else f"{float(value)!r}: not finite"
            raise RecordingError(f"{self.source}: column {name!r}, row {bad[0] + 1}: {what}")
        return out


def increasing(times: np.ndarray, source: str, column: str) -> None:
    """Refuse times (s) that do not strictly increase, naming the first row that is not after the one before."""
    bad = np.flatnonzero(np.diff(times) <= 0.0)
    if bad.size:
        k = int(bad[0])
        raise RecordingError(f"{source}: column {column!r}, row {k + 2}: {times[k + 1]:g} s is not after row {k + 1} "
                             f"({times[k]:g} s): times must increase (duplicate or unsorted)")


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _check_path(path: Path, source: str, what: str) -> None:
    if path.is_dir():
        raise RecordingError(f"{source}: is a directory, not a {what} table")
    if path.suffix.lower() not in SUFFIXES:
        raise RecordingError(f"{source}: unsupported suffix {path.suffix!r}: a {what} table is .csv or .parquet")
    if not path.is_file():
        raise RecordingError(f"{source}: no such file" if not path.exists()
                             else f"{source}: not a regular file: a {what} table is a .csv or .parquet file")


def _read_csv(path: Path, source: str) -> tuple[pd.DataFrame, str | None]:
    text = read_text(path, source, RecordingError, "cannot be parsed as CSV", encoding="utf-8-sig")
    lines = text.splitlines(keepends=True)
    count = 0
    while count < len(lines) and (lines[count].startswith("#") or not lines[count].strip()):
        count += 1
    header = [line[1:] for line in lines[:count]]
    header = "".join(line[1:] if line.startswith(" ") else line for line in header)
    body = "".join(lines[count:])
    if not body.strip():
        raise RecordingError(f"{source}: no column-name line: no data rows")
    try:
        frame = pd.read_csv(io.StringIO(body), dtype=str, keep_default_na=False, na_filter=False,
                            skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        raise RecordingError(f"{source}: cannot be parsed as CSV: {_one_line(exc)}") from None
    return frame, (header if header.strip() else None)


def _read_parquet(path: Path, source: str) -> tuple[pd.DataFrame, str | None]:
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise RecordingError(f"{source}: cannot be read as Parquet: {_one_line(exc)}") from None
    metadata = table.schema.metadata or {}
    header = metadata.get(HEADER_KEY)
    try:
        text = None if header is None else header.decode("utf-8")
    except UnicodeDecodeError:
        raise RecordingError(f"{source}: the Parquet metadata {HEADER_KEY.decode()} is not UTF-8 text") from None
    return table.to_pandas(), text


def read_table(path, source: str | None = None, what: str = "recording") -> Table:
    """The table at ``path`` (``source``: its label in messages, default the path as given);
    refused: an unsupported suffix, a missing file, a parse error, no data rows."""
    path = Path(path)
    source = str(path) if source is None else source
    _check_path(path, source, what)
    frame, header = (_read_csv if path.suffix.lower() == ".csv" else _read_parquet)(path, source)
    frame.columns = [str(c).strip() for c in frame.columns]
    if len(frame) == 0:
        raise RecordingError(f"{source}: no data rows")
    return Table(source=source, frame=frame, header_text=header)


def write_table(path, columns: dict[str, np.ndarray], header: str | None = None) -> Path:
    """Write ``columns`` (name -> (N,) floats) at ``path`` (suffix: CSV or Parquet) with the
    embedded ``header`` (TOML text; CSV: ``# `` comment lines, Parquet: schema metadata). Floats
    are written exactly: CSV with ``repr`` (the shortest text that reads back to the same float)."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise ValueError(f"{path}: unsupported suffix {path.suffix!r}: a recording table is .csv or .parquet")
    frame = pd.DataFrame({name: np.asarray(values, dtype=float) for name, values in columns.items()})
    if path.suffix.lower() == ".csv":
        comments = "".join(f"# {line}\n" if line else "#\n" for line in (header or "").splitlines())
        body = "\n".join(",".join(map(repr, map(float, row))) for row in frame.itertuples(index=False, name=None))
        path.write_text(comments + ",".join(frame.columns) + "\n" + body + "\n", encoding="utf-8")
        return path
    table = pa.Table.from_pandas(frame, preserve_index=False)
    if header is not None:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), HEADER_KEY: header.encode("utf-8")})
    pq.write_table(table, path)
    return path
