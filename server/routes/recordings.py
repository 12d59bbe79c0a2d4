"""Recordings of live runs (.rrd): the list, a download."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

from .. import recorder as recorder_mod
from .deps import CtxDep

__all__ = ["router"]

router = APIRouter(prefix="/api", tags=["recordings"])


@router.get("/recordings", summary="Recorded live runs (.rrd): name, size, duration; how to open them")
def get_recordings(ctx: CtxDep) -> dict:
    d = ctx.recordings_dir
    items = recorder_mod.list_recordings(d) if d else []
    for it in items:
        it["url"] = f"/api/recordings/{it['name']}"
        if ctx.review_links is not None:  # for the web viewer (/review/): a signed link, valid an hour
            it["review"] = ctx.review_links.path(it["name"])
    return {"directory": str(d) if d else None, "recordings": items,
            "open_with": ["review: the Rerun web viewer in this browser (/review/?url=<this console>/api/recordings/NAME)",
                          "rerun FILE.rrd  (the native viewer, ships with rerun-sdk: .venv/bin/rerun)"]}


@router.get("/recordings/{name}", summary="Download one recording", response_class=FileResponse)
def get_recording(name: str, ctx: CtxDep):
    if ctx.recordings_dir is None:
        raise HTTPException(404, "no recordings directory")
    path = recorder_mod.recording_path(ctx.recordings_dir, name)
    if path is None:
        raise HTTPException(404, f"no recording {name!r}")
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)
