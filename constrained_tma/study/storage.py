"""The sweep table and its store: lossless, resumable, one Parquet part per finished batch.

A sweep's output is a table file, ``OUT.parquet`` or ``OUT.csv``. While a sweep is unfinished,
the directory ``OUT.parquet.parts/`` (``OUT.csv.parts/``) beside it is the store itself:

``provenance.json``
    the scenario's dict (:meth:`Scenario.to_dict`), the solver options the rows were made
    with, the task key and the table's version (:data:`TABLE_VERSION`). A sweep with a
    different scenario, options or table version under the same output is refused, so rows
    of two set-ups are never mixed.
``part-<time>-<pid>.parquet``
    the rows of one finished batch, written to a ``.tmp`` name and renamed, so a part is either
    complete or absent. A killed sweep (Ctrl-C, SIGKILL) loses at most its batches in flight;
    leftover ``.tmp`` files are removed when the store is next opened.
``lock``
    the file an open store holds an exclusive ``flock`` on, so two sweeps never write one store.

The table file is written (atomically, through ``OUT.parquet.<pid>.tmp``) from the table's
rows and every part when a sweep completes, so a rerun with another solver adds that solver's
rows. A ``.parquet`` table carries the provenance in its metadata, so once it is written the
parts folder goes: the table alone is what the next sweep resumes from (its rows are finished
tasks) and checks its set-up against. A ``.csv`` table has no metadata: its parts folder stays
and holds its provenance. A ``.tmp`` file a write killed mid-way leaves beside the table is
removed when the store is next opened: every such write happens while the store holds its lock,
so while the lock is held none can be in progress. An existing file under the output that is not
a sweep table of this toolkit (no provenance) is refused, never overwritten. A rerun with
nothing left to solve (:meth:`TableStore.finished`) reads only: no lock, nothing written.

The task key is (scenario, solver, mode, frequency, amplitude, delay_std_s, turn_deg, run);
frequencies, amplitudes, noise levels and turns are kept as float64 bit for bit (Parquet, and
CSV through ``repr``), so a rerun finds its finished tasks. ``turn_deg`` is the first observer
leg's heading change (deg, :attr:`Scenario.turns`; 0 for a scenario without legs); a table
written before it joined the key reads with ``turn_deg = 0`` (its scenarios had no legs), and a
store written before is refused by its provenance's key.

Table versions
    Version 2 (general constraints, eq. 4.8) added the ``constraints`` column (each mode's
    constraints described, ``"; "``-joined :meth:`Constraint.describe`, ``""`` unconstrained)
    and made ``max_violation`` dimensionless (the largest violation over each constraint's
    scale; version 1: the speed violation in L/s). A store written before (version 1) is not
    resumed: the sweep is refused with a message to re-run into a new output. A version-1
    *table file* still reads: its ``constraints`` are filled from ``speed_min``/``speed_max``
    (speed was the only constraint then), and its ``max_violation`` stays in L/s.

    The columns ``true_range_end``, ``true_bearing_end``, ``err_range_end`` and
    ``err_bearing_end`` (range and bearing at the last sample time) came later within version 2;
    a table written before them reads with NaN there, and the report's claims at the end of the
    window say "not evaluated". So do the certificate's columns (issue 21): ``kkt_*`` (``Result.kkt``,
    :mod:`constrained_tma.model.certificate`), and ``starts``, ``minima``, ``minima_costs`` (the
    starts a solve took, the distinct minima among their successes and their costs; 1 start then).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..model.certificate import MEASURES
from ..model.constraints import Constraint, speed
from .outputs import (METADATA_KEY, PROVENANCE, OutputError, canonical, check_folder, first_difference, foreign,
                      make_folder, metadata_provenance, read_provenance, temporaries, temporary_name)

__all__ = ["COLUMNS", "KEY", "TABLE_VERSION", "StoreError", "TableStore", "check_output", "read_provenance",
           "read_table", "to_frame", "write_table"]

KEY = ("scenario", "solver", "mode", "frequency", "amplitude", "delay_std_s", "turn_deg", "run")
TABLE_VERSION = 2

# The sweep table's columns (the shared contract, common brief) and their dtypes.
_STATE = ("rx", "ry", "vx", "vy")
_POLAR = ("range", "bearing", "speed", "course")
_END = ("range", "bearing")  # at the last sample time (the end of the window) as well as at t = 0
COLUMNS: dict[str, str] = {
    "scenario": "str", "solver": "str", "mode": "str", "frequency": "float64", "amplitude": "float64",
    "delay_std_s": "float64", "turn_deg": "float64", "run": "int64", "seed": "int64", "phase_deg": "float64",
    "speed_min": "float64", "speed_max": "float64", "constraints": "str",
    "success": "bool", "status": "str", "message": "str", "iterations": "int64",
    "evaluations": "int64", "solve_time": "float64", "cost": "float64", "max_violation": "float64",
    **{f"x_{s}": "float64" for s in _STATE}, **{f"true_{s}": "float64" for s in _STATE},
    **{f"est_{p}": "float64" for p in _POLAR}, **{f"true_{p}": "float64" for p in _POLAR},
    **{f"err_{p}": "float64" for p in _POLAR},
    "mirror": "bool", "lambda": "float64", "qp_iterations": "float64", "kernel": "str",
    **{f"true_{p}_end": "float64" for p in _END}, **{f"err_{p}_end": "float64" for p in _END},
    **{f"kkt_{m}": "float64" for m in MEASURES},    # Result.kkt, the certificate
    "starts": "int64", "minima": "float64", "minima_costs": "str",   # Result.extras["starts"]
}
SUFFIXES = (".parquet", ".csv")


class StoreError(OutputError):
    """An output that cannot hold this sweep (wrong suffix, other scenario, not a sweep table, busy)."""


def to_frame(rows) -> pd.DataFrame:
    """Rows (dicts) or a DataFrame as the sweep table, columns in contract order with fixed dtypes.

    Extra columns are kept after the contract's; fixed dtypes make every part file share one
    schema, so parts concatenate and compare exactly.
    """
    frame = rows.copy() if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))
    if "constraints" not in frame and "speed_min" in frame:  # a version-1 table (module docstring)
        frame["constraints"] = _speed_constraints(frame["speed_min"], frame["speed_max"])
    if "turn_deg" not in frame and "frequency" in frame:  # before the turn axis: no legs, no turn
        frame["turn_deg"] = 0.0
    for name in COLUMNS:
        if name not in frame:
            frame[name] = pd.Series(dtype=COLUMNS[name], index=frame.index)
    frame["starts"] = frame["starts"].fillna(1)   # a table written before the column (issue 21): one start
    for name in ("message", "constraints", "kernel", "minima_costs"):  # CSV reads an empty text back as NaN
        if name in frame:
            frame[name] = frame[name].astype(object).fillna("")
    extra = [c for c in frame.columns if c not in COLUMNS]
    return frame[[*COLUMNS, *extra]].astype(COLUMNS).reset_index(drop=True)


def _speed_constraints(speed_min: pd.Series, speed_max: pd.Series) -> list[str]:
    """The ``constraints`` text of version-1 rows, whose only constraint was speed (L/s)."""
    return ["" if not np.isfinite(lo) else Constraint(speed(), lo, hi if np.isfinite(hi) else None).describe()
            for lo, hi in zip(speed_min.astype(float), speed_max.astype(float))]


def _replace_atomically(path: Path, write) -> Path:
    """Write through ``write(tmp_path)`` and rename onto ``path``: readers see all or nothing."""
    tmp = temporary_name(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _write_parquet(frame: pd.DataFrame, path: Path, provenance: dict | None = None) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(frame, preserve_index=False)
    if provenance is not None:
        metadata = dict(table.schema.metadata or {})
        metadata[METADATA_KEY] = json.dumps(provenance).encode()
        table = table.replace_schema_metadata(metadata)
    return _replace_atomically(path, lambda tmp: pq.write_table(table, tmp))


def write_table(frame: pd.DataFrame, path: str | Path, provenance: dict | None = None) -> Path:
    """Write the sweep table to ``.parquet`` (provenance in the file's metadata) or ``.csv``, atomically."""
    path = Path(path)
    if path.suffix == ".csv":
        # pandas writes floats through repr, which read_table parses back bit for bit.
        return _replace_atomically(path, lambda tmp: frame.to_csv(tmp, index=False))
    if path.suffix == ".parquet":
        return _write_parquet(frame, path, provenance)
    raise StoreError(f"{path}: a sweep table must end in {' or '.join(SUFFIXES)}")


def read_table(path: str | Path, frame=to_frame) -> pd.DataFrame:
    """Read a sweep table: a ``.parquet`` or ``.csv`` file, or a store's ``.parts`` directory;
    ``frame`` gives the rows their columns (another table's, e.g. the benchmark's)."""
    path = Path(path)
    if path.is_dir():
        parts = sorted(path.glob("part-*.parquet"))
        if not parts:
            raise StoreError(f"{path}: no sweep table parts in this directory")
        return frame(pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True))
    if not path.is_file():
        raise StoreError(f"{path}: no such sweep table")
    if path.suffix == ".parquet":
        return frame(pd.read_parquet(path))
    if path.suffix == ".csv":
        # pandas < 3 parses floats to "high" precision by default, not bit for bit.
        exact = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
        return frame(pd.read_csv(path, **exact))
    raise StoreError(f"{path}: a sweep table must end in {' or '.join(SUFFIXES)}")


def _check_existing(out: Path, key=KEY) -> None:
    """Refuse a wrong suffix, or an existing ``out`` that is not a sweep table of this toolkit."""
    if out.suffix not in SUFFIXES:
        raise StoreError(f"{out}: the output must end in {' or '.join(SUFFIXES)}")
    why = foreign(out, key) if os.path.lexists(out) else None
    if why is not None:
        raise StoreError(f"{out}: not a sweep table of this toolkit ({why}), so it will not be overwritten; "
                         "use another output, or remove it")


def check_output(out: str | Path) -> None:
    """Refuse, writing nothing, an output no sweep may write: a wrong suffix, an existing file that
    is not a sweep table of this toolkit, a folder that cannot be created or written."""
    out = Path(out)
    _check_existing(out)
    check_folder(out.parent, out)
    check_folder(out.with_name(out.name + ".parts"), out)


def _keys(frame: pd.DataFrame, key=KEY) -> set[tuple]:
    return set(zip(*(frame[k].tolist() for k in key)))


def _latest(*frames: pd.DataFrame, key=KEY, columns=to_frame) -> pd.DataFrame:
    """The rows of ``frames`` in order, a key's last row kept (``columns``: the table's frame function)."""
    frames = [f for f in frames if len(f)]
    if not frames:
        return columns([])
    frame = columns(pd.concat(frames, ignore_index=True))
    return frame.drop_duplicates(list(key), keep="last").reset_index(drop=True)


class TableStore:
    """The rows of one sweep set-up under ``out`` (see the module docstring for the layout).

    Use as a context manager: entering checks the output and the provenance (or records it for
    a new store), takes an exclusive lock so two sweeps never write one store, and removes
    leftover temporary files. :meth:`finished` tells, reading only, whether there is anything
    left to do. ``key`` and ``frame`` (the columns' function, :func:`to_frame`) make it the store
    of another table: the benchmark's (:mod:`constrained_tma.study.benchmark`).
    """

    def __init__(self, out: str | Path, provenance: dict, key=KEY, frame=to_frame):
        self.out, self.key, self.frame = Path(out), tuple(key), frame
        if self.out.suffix not in SUFFIXES:
            raise StoreError(f"{self.out}: the output must end in {' or '.join(SUFFIXES)}")
        self.parts_dir = self.out.with_name(self.out.name + ".parts")
        self.provenance = canonical(provenance)
        self._lock = None

    # -- opening ----------------------------------------------------------------------------
    def __enter__(self) -> "TableStore":
        self._check_read_only()  # before anything is written: a refused output gets no parts folder
        self._acquire_lock()
        try:
            self._check_provenance()
            for tmp in [*self.parts_dir.glob("*.tmp"), *temporaries(self.out)]:
                tmp.unlink(missing_ok=True)  # under the lock: no write of this store is in progress
        except BaseException:
            self._release_lock()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._release_lock()

    def finished(self, keys) -> pd.DataFrame | None:
        """Every row, when the output already holds each task of ``keys`` and nothing waits to be
        folded into the table (no parts folder beside a ``.parquet`` table, no leftover ``.tmp``);
        else None. Reads only (no lock, nothing written), so a finished table in a read-only
        folder reruns; refuses what entering refuses about the output and its set-up."""
        self._check_read_only(folder=False)
        if not self.out.is_file() or temporaries(self.out):
            return None
        if self.out.suffix == ".parquet" and os.path.lexists(self.parts_dir):
            return None
        table, parts = self._table_rows(), self._part_rows()
        held = _keys(table, self.key)
        if not set(keys) <= held or not _keys(parts, self.key) <= held:
            return None
        return _latest(table, parts, key=self.key, columns=self.frame)

    def _acquire_lock(self) -> None:
        make_folder(self.parts_dir, self.out)
        try:
            import fcntl
        except ImportError:  # no advisory locks (Windows): one writer per store is up to the user
            return
        for _ in range(3):
            lock = open(self.parts_dir / "lock", "w")
            try:
                # flock is released by the kernel when the holder dies, so a SIGKILL leaves no stale lock.
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                lock.close()
                raise StoreError(f"{self.out}: another sweep is writing to this output") from None
            try:  # a sweep that finished meanwhile removed the lock file (and its folder): lock anew
                if os.path.samestat(os.fstat(lock.fileno()), os.stat(self.parts_dir / "lock")):
                    self._lock = lock
                    return
            except OSError:
                pass
            lock.close()
            make_folder(self.parts_dir, self.out)
        raise StoreError(f"{self.out}: other sweeps keep finishing this output; try again")

    def _release_lock(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _start_over(self) -> str:
        held = [str(p) for p in (self.out, self.parts_dir) if os.path.lexists(p)]
        return f"remove {' and '.join(held) or self.out} to start over"

    def _compare(self, stored) -> None:
        """Refuse rows of another table version or another set-up (``stored``: a recorded provenance)."""
        version = stored.get("table", 1) if isinstance(stored, dict) else None
        if version != self.provenance.get("table", 1):
            raise StoreError(
                f"{self.out}: holds rows of sweep table version {version}, this sweep writes version "
                f"{self.provenance.get('table', 1)} (a constraints column, max_violation over each constraint's "
                f"scale); re-run into another output, or {self._start_over()}")
        if stored != self.provenance:
            raise StoreError(
                f"{self.out}: holds rows of a different set-up ({first_difference(stored, self.provenance)}); "
                f"use another output, or {self._start_over()}")

    def _check_read_only(self, folder: bool = True) -> None:
        """The output (an existing file must be a sweep table of this toolkit, the folder
        writable unless ``folder`` is False) and every provenance recorded under it; writes nothing."""
        _check_existing(self.out, self.key)
        if folder:
            check_folder(self.out.parent, self.out)
            check_folder(self.parts_dir, self.out)
        if self.out.suffix == ".parquet" and self.out.is_file():
            self._compare(metadata_provenance(self.out))
        path = self.parts_dir / PROVENANCE
        if path.is_file():
            try:
                stored = json.loads(path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise StoreError(f"{path}: unreadable ({exc}); remove {self.parts_dir} to start over") from None
            self._compare(stored)

    def _check_provenance(self) -> None:
        """Under the lock: the checks again (a sweep may have finished meanwhile), and a new
        store's provenance recorded."""
        self._check_read_only()
        path = self.parts_dir / PROVENANCE
        if not path.exists():
            _replace_atomically(path, lambda tmp: tmp.write_text(json.dumps(self.provenance, indent=1)))

    # -- rows ------------------------------------------------------------------------------
    def parts(self) -> list[Path]:
        return sorted(self.parts_dir.glob("part-*.parquet"))

    def _table_rows(self) -> pd.DataFrame:
        return read_table(self.out, self.frame) if self.out.is_file() else self.frame([])

    def _part_rows(self) -> pd.DataFrame:
        parts = self.parts()
        return self.frame(pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)) if parts else self.frame([])

    def read(self) -> pd.DataFrame:
        """Every row written so far: the table's (a finished sweep's), then the parts' (a key's
        latest row is kept: a part's over the table's, a later part's over an earlier one's)."""
        return _latest(self._table_rows(), self._part_rows(), key=self.key, columns=self.frame)

    def done_keys(self) -> set[tuple]:
        """Keys of the finished tasks."""
        return _keys(self.read(), self.key)

    def append(self, rows: list[dict]) -> Path | None:
        """Write one batch's rows as a new part, atomically."""
        if not rows:
            return None
        name = f"part-{time.time_ns():020d}-{os.getpid()}.parquet"
        return _write_parquet(self.frame(rows), self.parts_dir / name)

    def write_table(self, frame: pd.DataFrame) -> Path:
        """Write ``frame`` (normally :meth:`read`, sorted: the finished sweep) as the output table.
        A ``.parquet`` table then holds the rows and the provenance, and the parts folder goes."""
        path = write_table(frame, self.out, self.provenance)
        if self.out.suffix == ".parquet":
            self._remove_parts()
        return path

    def _remove_parts(self) -> None:
        """Remove the parts folder (its parts, provenance and the lock, still held): what the
        table now holds. Anything else found in it is left, and the folder with it."""
        for path in [*self.parts(), *self.parts_dir.glob("*.tmp"), self.parts_dir / PROVENANCE,
                     self.parts_dir / "lock"]:
            path.unlink(missing_ok=True)
        try:
            self.parts_dir.rmdir()
        except OSError:
            pass
