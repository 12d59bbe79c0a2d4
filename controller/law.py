"""A control law as the loops see it: the offline loop and the controller node call exactly this."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Law:
    """``init(inp, ref) -> state``; ``step(state, inp, ref) -> (tau (6 + n_joints,), telemetry,
    state)``. ``params`` (a PPCParams) carries the envelope constants the loops log and check;
    ``vehicle_dofs`` the controlled body DoFs (zeta = [nu_body[vehicle_dofs], qd_joints])."""

    mode: str
    params: object
    init: Callable
    step: Callable
    vehicle_dofs: tuple[int, ...]
    #: the law is controller/ppc.py's as it stands (``params`` a PPCParams, ``step`` its
    #: ``ppc_step``): the offline loop may then run it inside its compiled body (uvms/loop_kernel.py)
    ppc_kernel: bool = False
