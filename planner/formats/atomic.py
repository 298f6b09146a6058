"""The one way stringfold puts a file on disk: whole or not at all.

Every writer goes through :func:`write_bytes_atomic`: the bytes go to a temporary file with a
unique name in the destination's folder (so concurrent runs writing the same folder never
share one), are flushed and fsynced, and the file is renamed over the destination
(``os.replace``, atomic on POSIX and Windows); the folder is fsynced afterwards where the
platform allows. An interrupted write leaves the old file (or none) and no temporary file.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

__all__ = ["json_bytes", "write_bytes_atomic", "write_files", "write_json_atomic",
           "write_text_atomic"]


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # e.g. Windows cannot open a folder
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see the module's docstring); returns the path.

    The folder must exist. Raises ``OSError`` as the file system does; nothing is left
    behind then.
    """
    path = Path(path)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise
    _fsync_folder(path.parent)
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """:func:`write_bytes_atomic` of ``text`` in UTF-8."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def json_bytes(obj) -> bytes:
    """The JSON stringfold writes: one-space indents, UTF-8, a final newline."""
    return (json.dumps(obj, indent=1) + "\n").encode("utf-8")


def write_json_atomic(path: str | Path, obj) -> Path:
    """:func:`write_bytes_atomic` of :func:`json_bytes` of ``obj``."""
    return write_bytes_atomic(path, json_bytes(obj))


def write_files(folder: str | Path, blobs: dict[str, bytes]) -> list[Path]:
    """Write ``{name: bytes}`` into ``folder`` (created if needed), each file atomically;
    returns the paths in order."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return [write_bytes_atomic(folder / name, blob) for name, blob in blobs.items()]
