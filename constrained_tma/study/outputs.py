"""Output paths: the folder a file goes in, checked before anything is written; the temporary
names of atomic writes (so a rerun can find what a killed write left); what an existing
output is: a sweep table of this toolkit (its provenance, :mod:`constrained_tma.study.storage`) or not;
and how two provenances compare (:func:`canonical`, :func:`first_difference`).

Every refusal is an :class:`OutputError` (a ValueError) whose one line names the file it was
for and says what is wrong with which path: a folder that cannot be created, a path on the way
that is not a folder, a folder that is not writable.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

__all__ = ["METADATA_KEY", "PROVENANCE", "OutputError", "canonical", "check_folder", "first_difference", "foreign",
           "make_folder", "metadata_provenance", "read_provenance", "temporaries", "temporary_name"]

PROVENANCE = "provenance.json"  # in a store's parts folder
METADATA_KEY = b"constrained_tma.provenance"  # in a .parquet table's metadata


class OutputError(ValueError):
    """An output path that cannot be written (one line naming it)."""


def check_folder(folder: Path, target: Path) -> None:
    """Refuse, without writing anything, a ``folder`` (for the file ``target``) that cannot be
    made or written: the nearest path of it that exists must be a writable folder."""
    folder = Path(folder)
    probe = folder
    while not os.path.lexists(probe) and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        if probe == folder:
            raise OutputError(f"{target}: {folder} is not a folder")
        raise OutputError(f"{target}: cannot create folder {folder}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"{target}: folder {probe} is not writable")


def make_folder(folder: Path, target: Path) -> None:
    """Create ``folder`` (and its parents) for the file ``target``; every failure one line."""
    check_folder(folder, target)
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # e.g. /proc, a read-only mount: the folder looked fine but cannot be made
        raise OutputError(f"{target}: cannot create folder {folder}: {exc.strerror or exc}") from None


def temporary_name(path: Path) -> Path:
    """Where an atomic write of ``path`` by this process writes first: ``NAME.<pid>.tmp`` beside it."""
    return path.with_name(f"{path.name}.{os.getpid()}.tmp")


def temporaries(path: Path) -> list[Path]:
    """Every ``NAME.<pid>.tmp`` beside ``path`` (what an atomic write killed mid-way leaves)."""
    pattern = re.compile(re.escape(path.name) + r"\.[0-9]+\.tmp")
    try:
        with os.scandir(path.parent) as entries:
            return sorted(path.parent / e.name for e in entries if pattern.fullmatch(e.name))
    except OSError:  # no such folder (yet), or not readable: nothing to find
        return []


def read_provenance(path: str | Path) -> dict | None:
    """The set-up a sweep table was written with (scenario dict, options), or None if unknown.

    Looked up in the ``.parquet`` file's metadata, else in the store's ``provenance.json``
    (beside a ``.csv`` table, or inside a ``.parts`` directory).
    """
    path = Path(path)
    if path.suffix == ".parquet" and path.is_file():
        stored = metadata_provenance(path)
        if stored is not None:
            return stored
    parts = path if path.is_dir() else path.with_name(path.name + ".parts")
    record = parts / PROVENANCE
    return json.loads(record.read_text()) if record.is_file() else None


def metadata_provenance(path: Path) -> dict | None:
    """The provenance in a ``.parquet`` file's metadata (None without; pyarrow's error if it is no Parquet)."""
    import pyarrow.parquet as pq

    stored = (pq.read_schema(path).metadata or {}).get(METADATA_KEY)
    return None if stored is None else json.loads(stored)


def foreign(out: Path, key) -> str | None:
    """Why the existing ``out`` is not a sweep table this toolkit wrote (None when it is one): a
    ``.parquet`` table carries its provenance in its metadata; a ``.csv`` table has the ``key``
    columns and its store's ``provenance.json`` beside it."""
    if not out.is_file():
        return "a folder" if out.is_dir() else "not a regular file"
    if out.suffix == ".parquet":
        try:
            return None if metadata_provenance(out) is not None else "no provenance in its metadata"
        except (OSError, ValueError):  # pyarrow.ArrowInvalid and json's errors are ValueErrors
            return "not a readable Parquet file"
    try:
        with open(out, encoding="utf-8", newline="") as f:
            header = f.readline(1 << 16).rstrip("\r\n").split(",")
    except (OSError, ValueError):
        return "not a text file"
    if not set(key) <= set(header):
        return "not the sweep table's columns"
    record = out.with_name(out.name + ".parts") / PROVENANCE
    return None if record.is_file() else f"no {record} beside it"


def canonical(data) -> object:
    """JSON round trip: tuples become lists and floats keep their bits, so dicts compare as stored."""
    return json.loads(json.dumps(data))


def first_difference(stored, current, path: str = "") -> str:
    """Where two JSON-like values first differ, as ``path: stored -> current``."""
    if isinstance(stored, dict) and isinstance(current, dict):
        for key in sorted(set(stored) | set(current)):
            if stored.get(key, "<absent>") != current.get(key, "<absent>"):
                return first_difference(stored.get(key, "<absent>"), current.get(key, "<absent>"),
                                         f"{path}.{key}" if path else key)
    if isinstance(stored, list) and isinstance(current, list) and len(stored) == len(current):
        for i, (a, b) in enumerate(zip(stored, current)):
            if a != b:
                return first_difference(a, b, f"{path}[{i}]")
    def short(value):
        text = json.dumps(value)
        return text if len(text) <= 60 else text[:57] + "..."
    return f"{path or 'value'}: {short(stored)} -> {short(current)}"
