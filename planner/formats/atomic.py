"""Writing output files so an interrupted run leaves nothing half-written."""
from __future__ import annotations

from pathlib import Path

__all__ = ["write_files"]


def write_files(folder: str | Path, blobs: dict[str, bytes]) -> list[Path]:
    """Write ``{name: bytes}`` into ``folder`` (created if needed), each file to a
    temporary name first and renamed; returns the paths in order."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, blob in blobs.items():
        path = folder / name
        tmp = path.with_name(name + ".part")
        tmp.write_bytes(blob)
        tmp.replace(path)
        out.append(path)
    return out
