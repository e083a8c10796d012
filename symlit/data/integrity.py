"""What symlit's own cache files should be, recorded when written and checked when read.

A :class:`FileRecord` holds a file's size, modification time and CRC-32. Checking a file
whose size and time are those recorded costs one ``stat``; a file whose time changed (a
second tool wrote it, a copy moved it) is read whole and passes only with the recorded
checksum. A truncated, deleted, zero-filled or overwritten file fails. Caches keep the
records of their files in a manifest beside them and rebuild what fails.
"""

from __future__ import annotations

import json
import os
import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple


class FileRecord(NamedTuple):
    """A file's size (bytes), modification time (ns) and CRC-32 (a tuple: a manifest of a
    render holds thousands, read at every start)."""

    size: int
    mtime_ns: int
    crc32: int


def file_crc32(path: Path, chunk: int = 1 << 22) -> int:
    """CRC-32 of the whole file."""
    crc = 0
    with path.open("rb") as stream:
        while block := stream.read(chunk):
            crc = zlib.crc32(block, crc)
    return crc


def record_file(path: Path) -> FileRecord:
    """The record of ``path`` as it is now."""
    stat = path.stat()
    return FileRecord(stat.st_size, stat.st_mtime_ns, file_crc32(path))


def check_file(path: str | Path, record: FileRecord) -> str | None:
    """Why ``path`` is not what ``record`` says (missing, another size, other bytes), or
    None where it is."""
    try:  # one stat, without pathlib's parsing: a render's check makes thousands
        stat = os.stat(path)
    except FileNotFoundError:
        return f"{path}: missing"
    if stat.st_size != record.size:
        return f"{path}: {stat.st_size} bytes, expected {record.size} (truncated or overwritten)"
    if stat.st_mtime_ns != record.mtime_ns and file_crc32(Path(path)) != record.crc32:
        return f"{path}: its bytes differ from those written (checksum)"
    return None


def restore_time(path: Path, record: FileRecord) -> None:
    """Give a file rewritten with its recorded bytes its recorded time back, so that caches
    keyed by file times (the instance index, the prepared instances) stay valid."""
    os.utime(path, ns=(record.mtime_ns, record.mtime_ns))


def write_manifest(root: Path, paths: Iterable[Path], manifest: Path) -> None:
    """Record ``paths`` (under ``root``) in ``manifest`` (JSON, written whole or not)."""
    records = {str(path.relative_to(root)): record_file(path)._asdict() for path in paths}
    partial = manifest.with_name(f"{manifest.name}.partial-{os.getpid()}")
    partial.write_text(json.dumps(records, sort_keys=True))
    partial.replace(manifest)


def parse_record(entry: dict) -> FileRecord:
    """A record from its JSON form (``KeyError``, ``TypeError`` or ``ValueError`` where
    it is not one)."""
    return FileRecord(int(entry["size"]), int(entry["mtime_ns"]), int(entry["crc32"]))


def read_manifest(manifest: Path) -> dict[str, FileRecord] | None:
    """The records of a manifest, or None where it is missing or unreadable."""
    try:
        entries = json.loads(manifest.read_text())
        return {name: parse_record(entry) for name, entry in entries.items()}
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def failed_files(root: Path, records: dict[str, FileRecord]) -> dict[str, str]:
    """The recorded files under ``root`` that fail their check, with why."""
    base = os.fspath(root)
    failures = {}
    for name, record in records.items():
        why = check_file(os.path.join(base, name), record)
        if why is not None:
            failures[name] = why
    return failures
