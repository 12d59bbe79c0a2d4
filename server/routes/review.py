"""Review in the browser: the Rerun web viewer served by the console itself under ``/review/``
(``server.review``; docs/console.md "Recordings"). ``/review/?url=<this console>/api/recordings/NAME``
opens that recording; like ``/api/*`` it needs a login (the gate, server/security.py)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, RedirectResponse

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
