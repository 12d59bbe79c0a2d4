"""The console's REST API and websockets, one FastAPI ``APIRouter`` per concern.

| module | routes |
|---|---|
| ``session`` | ``/api/login``, ``/api/session``, ``/api/logout``, ``/api/password`` |
| ``lease`` | ``/api/lease`` and its ``request``, ``answer``, ``force``, ``release``, ``heartbeat`` |
| ``users`` | ``/api/users``, ``/api/users/{name}``, ``/api/audit`` (admins) |
| ``params`` | ``/api/params`` |
| ``reference`` | ``/api/reference``, ``/api/reference/preview`` |
| ``ops`` | ``/api/ops`` |
| ``faults`` | ``/api/faults``, ``/api/faults/inject``, ``/api/faults/clear`` (the simulator's live faults) |
| ``recordings`` | ``/api/recordings``, ``/api/recordings/{name}`` |
| ``telemetry`` | ``/ws/telemetry`` (and its frame producer), ``/api/status``, ``/api/description``, ``/api/events`` |
| ``view3d`` | ``/api/camera``; ``/viser``, ``/viser/...`` (the proxied 3D view) |
| ``review`` | ``/review``, ``/review/...`` (the Rerun web viewer, served by the console: server/review.py) |

``deps`` holds what they share: the application's context and the guard dependencies
(:class:`~uvms.server.routes.deps.Command` and friends) that :func:`check_guarded` requires of
every state-changing route.
"""

from __future__ import annotations

from . import faults, lease, ops, params, recordings, reference, review, session, telemetry, users, view3d
from .deps import check_guarded

__all__ = ["ROUTERS", "check_guarded", "view3d"]

#: every router, included in this order by ``server.app.create_app`` (view3d's viser proxy apart)
ROUTERS = (session.router, lease.router, users.router, telemetry.router, params.router, reference.router,
           view3d.router, ops.router, faults.router, recordings.router, review.router)
