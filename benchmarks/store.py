"""Result files of a run, written atomically (temp file in the same folder + ``os.replace``).

Layout of an output folder::

    <out>/cells/<cell_id>.json    one record per finished cell (its existence = cell done)
    <out>/cells/<cell_id>.npz     its time series (when the suite keeps them)
    <out>/records.csv             tidy rows, one per cell of the run (written at the end)
    <out>/records.jsonl           the same rows as JSON lines
    <out>/manifest.json           the suite, the command, provenance

Provenance (in every record): ``git_commit`` and ``versions`` from :mod:`hri_games.provenance`
(``"unknown"`` where not known), ``config_hash`` (= ``cell_id``, the hash of everything that
determines the episode) and the seeds.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "read_cell",
    "records_to_csv",
    "write_cell",
]


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so readers see the old file or the new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _clean(value: Any) -> Any:
    """NaN and inf as None (valid JSON), recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def to_json(record: dict[str, Any]) -> str:
    """One record as compact JSON (NaN -> null)."""
    return json.dumps(_clean(json.loads(json.dumps(record, default=_json_default))), sort_keys=True)


def from_json(text: str) -> dict[str, Any]:
    """Inverse of :func:`to_json` (null -> NaN for metric values)."""
    record = json.loads(text)
    return {k: (float("nan") if v is None else v) for k, v in record.items()}


def cell_paths(out: str | Path, cell_id: str) -> tuple[Path, Path]:
    """``(record .json, time series .npz)`` of a cell in an output folder."""
    folder = Path(out) / "cells"
    return folder / f"{cell_id}.json", folder / f"{cell_id}.npz"


def write_cell(out: str | Path, record: dict[str, Any]) -> Path:
    """Write a finished cell's record atomically; returns its path."""
    path, _ = cell_paths(out, record["cell_id"])
    atomic_write_text(path, to_json(record))
    return path


def read_cell(out: str | Path, cell_id: str) -> dict[str, Any] | None:
    """A finished cell's record, or None if it has not finished (or its file is unreadable)."""
    path, _ = cell_paths(out, cell_id)
    try:
        return from_json(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _csv_value(value: Any) -> Any:
    if isinstance(value, dict | list | tuple):
        return json.dumps(_clean(value), sort_keys=True, default=_json_default)
    if isinstance(value, float) and math.isnan(value):
        return ""
    return value


def records_to_csv(records: Iterable[dict[str, Any]], columns: list[str] | None = None) -> str:
    """Tidy CSV text: one row per record, the union of keys as columns (first-seen order)."""
    records = list(records)
    if columns is None:
        columns = list(dict.fromkeys(k for r in records for k in r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in records:
        writer.writerow({k: _csv_value(r.get(k, "")) for k in columns})
    return buf.getvalue()


def write_records(out: str | Path, records: list[dict[str, Any]]) -> tuple[Path, Path]:
    """``records.csv`` and ``records.jsonl`` in ``out``, both atomically."""
    out = Path(out)
    csv_path, jsonl_path = out / "records.csv", out / "records.jsonl"
    atomic_write_text(csv_path, records_to_csv(records))
    atomic_write_text(jsonl_path, "".join(to_json(r) + "\n" for r in records))
    return csv_path, jsonl_path


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``records.jsonl`` file (or of ``<folder>/records.jsonl``)."""
    path = Path(path)
    if path.is_dir():
        path = path / "records.jsonl"
    return [from_json(line) for line in path.read_text(encoding="utf-8").splitlines() if line]
