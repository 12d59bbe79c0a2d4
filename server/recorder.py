"""Recordings of live runs: listing (and, below, the live recorder).

Every recording is ``<dir>/<name>.rrd`` with a sidecar ``<name>.json`` (scenario, start time,
duration, samples, whether it is still being written).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

__all__ = ["list_recordings", "recording_path"]

_NAME = re.compile(r"^[A-Za-z0-9._-]+\.rrd$")


def recording_path(directory: Path, name: str) -> Path | None:
    """The file of recording ``name`` in ``directory`` (None when absent or not a plain name)."""
    if not _NAME.match(name):
        return None
    p = Path(directory) / name
    return p if p.is_file() else None


def list_recordings(directory: Path | None) -> list[dict]:
    """Recordings in ``directory``, newest first: name, size_bytes, duration_s, started, active."""
    if directory is None or not Path(directory).is_dir():
        return []
    out = []
    for p in Path(directory).glob("*.rrd"):
        meta: dict = {}
        side = p.with_suffix(".json")
        if side.is_file():
            try:
                meta = json.loads(side.read_text())
            except (OSError, ValueError):
                meta = {}
        st = p.stat()
        out.append({"name": p.name, "size_bytes": st.st_size, "modified": st.st_mtime,
                    "duration_s": meta.get("duration_s"), "started": meta.get("started"),
                    "scenario": meta.get("scenario"), "samples": meta.get("samples"),
                    "active": bool(meta.get("active", False))})
    out.sort(key=lambda r: r["modified"], reverse=True)
    return out
