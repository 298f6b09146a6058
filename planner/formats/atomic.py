"""The one way stringfold puts a file on disk: whole or not at all.

Every writer goes through :func:`write_bytes_atomic`: the bytes go to a temporary file with a
unique name in the destination's folder (so concurrent runs writing the same folder never
share one), are flushed and fsynced, and the file is renamed over the destination
(``os.replace``, atomic on POSIX and Windows); the folder is fsynced afterwards where the
platform allows. An interrupted write leaves the old file (or none) and no temporary file.
A folder of files is written as one by :func:`write_files` (staged beside it, then renamed).
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
import uuid
from pathlib import Path

__all__ = ["interrupt_deferred", "json_bytes", "write_bytes_atomic", "write_files",
           "write_json_atomic", "write_text_atomic"]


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
    """Write ``{name: bytes}`` into ``folder`` as one: all of them or none.

    The files are written into a hidden staging folder beside ``folder``
    (``.NAME.XXXXXXXX.part``) and fsynced; then a new ``folder`` is that staging folder
    renamed (it appears whole), and in an existing one each file replaces its namesake
    (``os.replace``; its other files are left alone). Ctrl-C is held back for those
    renames and acted on after them. An exception or Ctrl-C before them leaves no
    ``folder`` that did not exist, an existing one as it was, and no staging folder.
    The parent folders are created if needed. Returns the paths in order.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    stage = folder.parent / f".{folder.name}.{uuid.uuid4().hex[:8]}.part"
    stage.mkdir()  # the umask's mode (not mkdtemp's 0700): it may become ``folder``
    try:
        for name, blob in blobs.items():
            path = stage / name
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "xb") as f:
                f.write(blob)
                f.flush()
                os.fsync(f.fileno())
        with interrupt_deferred():
            _install(stage, folder, list(blobs))
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return [folder / name for name in blobs]


def _install(stage: Path, folder: Path, names: list[str]) -> None:
    """Move the staged files into ``folder``: the whole staging folder when ``folder`` does
    not exist (or is empty), else file by file."""
    try:
        os.rename(stage, folder)
    except OSError:
        if not folder.is_dir():
            raise
        for name in names:
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / name, folder / name)
        shutil.rmtree(stage, ignore_errors=True)
    _fsync_folder(folder)
    _fsync_folder(folder.parent)


@contextlib.contextmanager
def interrupt_deferred():
    """Hold Ctrl-C (SIGINT) back for the block; one that came is acted on after it (the
    handler that was in place is called). Only in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
        if caught and callable(previous):
            previous(signal.SIGINT, None)
