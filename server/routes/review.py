"""Review in the browser: the Rerun web viewer served by the console itself under ``/review/``
(``server.review``; docs/console.md "Recordings"). ``/review/?url=<this console>/review/rrd/...``
opens that recording; like ``/api/*`` the viewer needs a login (the gate, server/security.py); the
recording itself comes by its signed link (the viewer's fetch carries no cookie)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, RedirectResponse

from .. import recorder as recorder_mod
from ..review import CSP, VIEWER_FILES
from .deps import CtxDep

__all__ = ["router"]

router = APIRouter(include_in_schema=False)

_MEDIA = {"html": "text/html; charset=utf-8", "js": "text/javascript", "wasm": "application/wasm",
          "ico": "image/x-icon", "png": "image/png"}


@router.get("/review")
def review_root(request: Request) -> RedirectResponse:
    q = request.url.query
    return RedirectResponse("/review/" + (f"?{q}" if q else ""))


@router.get("/review/rrd/{exp}/{sig}/{name}")
def review_recording(exp: int, sig: str, name: str, ctx: CtxDep):
    """One recording for the web viewer, by the signed link of the recordings list (the viewer's
    fetch carries no cookie: the link is the proof; server/review.py ``RecordingLinks``)."""
    links = ctx.review_links
    if links is None or ctx.recordings_dir is None or not links.valid(name, exp, sig):
        raise HTTPException(403, "this review link is not valid or has expired: open the recording again from "
                                 "the console's recordings list")
    path = recorder_mod.recording_path(ctx.recordings_dir, name)
    if path is None:
        raise HTTPException(404, f"no recording {name!r}")
    return FileResponse(path, media_type="application/octet-stream", headers={"Cache-Control": "private, no-store"})


@router.get("/review/{name:path}")
def review_file(name: str, ctx: CtxDep):
    name = name or "index.html"
    if name not in VIEWER_FILES:
        raise HTTPException(404, f"no viewer file {name!r}")
    if ctx.review is None:
        raise HTTPException(404, "this console keeps no recordings, so it serves no viewer")
    try:
        d = ctx.review.ready()  # copied once per Rerun version (seconds), then from the cache
    except RuntimeError as e:
        raise HTTPException(503, str(e)) from None
    return FileResponse(d / name, media_type=_MEDIA[name.rsplit(".", 1)[1]],
                        headers={"Content-Security-Policy": CSP, "Cache-Control": "private, max-age=86400",
                                 "X-Content-Type-Options": "nosniff"})
