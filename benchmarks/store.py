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

Records prove themselves: each carries ``schema_version`` (:data:`SCHEMA_VERSION`) and
``checksum``, the SHA-256 of its canonical JSON without that key, and, when it has a time series,
``timeseries_sha256`` of the ``.npz`` bytes. :func:`check_cell` reads a record back and says why
it cannot be trusted (missing, unreadable, another cell's, another schema, a failed checksum, a
bad time series), so a resumed run re-runs exactly those cells. Temporary files start with a dot
and contain ``.tmp`` (:func:`sweep_temporary`); :func:`lock_out_dir` takes an exclusive lock on an
output folder for the length of a run.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import io
import json
import math
import os
import secrets
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "SCHEMA_VERSION",
    "CellCheck",
    "OutDirLockedError",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_cell",
    "lock_out_dir",
    "read_cell",
    "records_to_csv",
    "stamp",
    "sweep_temporary",
    "write_cell",
    "write_series",
]

SCHEMA_VERSION = 2  # 2: config_hash, schema_version, checksum and timeseries_sha256 checked


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so readers see the old file or the new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Not tempfile.mkstemp: it creates mode 0600 whatever the umask, and os.replace keeps that
    # mode, so results would be private. os.open's 0666 is masked by the umask like open()'s.
    tmp = path.parent / f".{path.name}.{secrets.token_hex(8)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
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


def checksum(record: dict[str, Any]) -> str:
    """SHA-256 of the record's canonical JSON (:func:`to_json`) without its ``checksum`` key."""
    body = {k: v for k, v in record.items() if k != "checksum"}
    return hashlib.sha256(to_json(body).encode("utf-8")).hexdigest()


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def cell_paths(out: str | Path, cell_id: str) -> tuple[Path, Path]:
    """``(record .json, time series .npz)`` of a cell in an output folder."""
    folder = Path(out) / "cells"
    return folder / f"{cell_id}.json", folder / f"{cell_id}.npz"


def stamp(record: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``record`` with ``schema_version`` and its ``checksum``."""
    record = {**record, "schema_version": SCHEMA_VERSION}
    record["checksum"] = checksum(record)
    return record


def write_cell(out: str | Path, record: dict[str, Any]) -> Path:
    """Write a finished cell's record atomically, :func:`stamp`-ed (unless it is already)."""
    path, _ = cell_paths(out, record["cell_id"])
    if record.get("checksum") != checksum(record):
        record = stamp(record)
    atomic_write_text(path, to_json(record))
    return path


def write_series(out: str | Path, cell_id: str, series) -> tuple[str, str]:
    """Save a cell's time series atomically; ``(path relative to out, SHA-256 of the file)``.

    The temporary file is removed on every error (a full disk, an interrupt), so no partial
    ``.npz`` stays behind.
    """
    _, npz = cell_paths(out, cell_id)
    npz.parent.mkdir(parents=True, exist_ok=True)
    # Created by the save itself (not tempfile.mkstemp, whose 0600 the umask would not loosen).
    tmp = npz.parent / f".{npz.stem}.{secrets.token_hex(8)}.tmp.npz"
    try:
        series.save(tmp)
        digest = file_sha256(tmp)
        os.replace(tmp, npz)  # readers see the whole file or none
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return str(npz.relative_to(out)), digest


@dataclass(frozen=True)
class CellCheck:
    """What :func:`check_cell` found: the record if it can be trusted, else why not."""

    record: dict[str, Any] | None
    problem: str = ""  # "" when the record is trusted

    @property
    def ok(self) -> bool:
        return self.record is not None and not self.problem


def check_cell(out: str | Path, cell_id: str, *, series: bool | None = None) -> CellCheck:
    """Read back a cell's record and verify it (module docstring); never raises on bad files.

    ``series``: also verify the time series (default: if the record names one).
    """
    path, _ = cell_paths(out, cell_id)
    if not path.exists():
        return CellCheck(None, "missing")
    try:
        raw = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return CellCheck(None, f"unreadable ({type(exc).__name__}: {exc})")
    if not isinstance(raw, dict):
        return CellCheck(None, f"unreadable (a JSON {type(raw).__name__}, not an object)")
    version = raw.get("schema_version")
    if version != SCHEMA_VERSION:
        return CellCheck(None, f"schema version {version!r}, this version writes {SCHEMA_VERSION}")
    if raw.get("checksum") != checksum(raw):
        return CellCheck(None, "checksum mismatch (the record was changed after it was written)")
    for key in ("cell_id", "config_hash"):
        if raw.get(key) != cell_id:
            return CellCheck(None, f"record of another cell ({key} {raw.get(key)!r})")
    record = {k: (float("nan") if v is None else v) for k, v in raw.items()}
    rel = record.get("timeseries")
    if (series is None and rel) or series:
        problem = _series_problem(Path(out), record)
        if problem:
            return CellCheck(record, problem)
    return CellCheck(record)


def _series_problem(out: Path, record: dict[str, Any]) -> str:
    rel = record.get("timeseries")
    if not isinstance(rel, str) or not rel:
        return "no time series"
    path = out / rel
    if not path.is_file():
        return f"time series {rel} missing"
    if file_sha256(path) != record.get("timeseries_sha256"):
        return f"time series {rel} fails its checksum"
    return ""


def series_problem(out: str | Path, record: dict[str, Any]) -> str:
    """Why a record's time series cannot be used ("" if it can): missing, changed, absent."""
    return _series_problem(Path(out), record)


def read_cell(out: str | Path, cell_id: str) -> dict[str, Any] | None:
    """A finished cell's record if :func:`check_cell` trusts it, else None."""
    found = check_cell(out, cell_id)
    return found.record if found.ok else None


def sweep_temporary(out: str | Path) -> list[Path]:
    """Remove the temporary files a killed run left in ``out`` and ``out/cells``; their paths."""
    removed = []
    for folder in (Path(out), Path(out) / "cells"):
        if folder.is_dir():
            for path in folder.glob(".*.tmp*"):
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                    removed.append(path)
    return removed


class OutDirLockedError(RuntimeError):
    """Another run holds the output folder's lock."""


@contextlib.contextmanager
def lock_out_dir(out: str | Path) -> Iterator[Path]:
    """Hold an exclusive lock on ``out`` (``out/.lock``, released when the process ends, even
    on kill -9); a second run on the same folder raises :class:`OutDirLockedError` at once."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / ".lock"
    fh = open(path, "a+")  # noqa: SIM115 - held open for the lock's lifetime
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "unknown"
            raise OutDirLockedError(
                f"output folder {out} is in use by another run (process {holder}); wait for "
                "it to finish or choose another --out"
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        yield path
    finally:
        fh.close()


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
    return _csv(records, columns)


def record_columns(records: Iterable[dict[str, Any]], first: Iterable[str] = ()) -> list[str]:
    """``first`` (those present), then every other key sorted: the same order however the
    records were made (a fresh run or a resumed one)."""
    records = list(records)
    keys = {k for r in records for k in r}
    head = [k for k in dict.fromkeys(first) if k in keys]
    return head + sorted(keys - set(head))


def _csv(records: list[dict[str, Any]], columns: list[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in records:
        writer.writerow({k: _csv_value(r.get(k, "")) for k in columns})
    return buf.getvalue()


def write_records(
    out: str | Path, records: list[dict[str, Any]], first: Iterable[str] = ()
) -> tuple[Path, Path]:
    """``records.csv`` (columns: ``first``, then the rest sorted) and ``records.jsonl``."""
    out = Path(out)
    csv_path, jsonl_path = out / "records.csv", out / "records.jsonl"
    atomic_write_text(csv_path, records_to_csv(records, record_columns(records, first)))
    atomic_write_text(jsonl_path, "".join(to_json(r) + "\n" for r in records))
    return csv_path, jsonl_path


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``records.jsonl`` file (or of ``<folder>/records.jsonl``)."""
    path = Path(path)
    if path.is_dir():
        path = path / "records.jsonl"
    return [from_json(line) for line in path.read_text(encoding="utf-8").splitlines() if line]
