"""Thruster layouts, control allocation and the thruster lag.

The vehicle wrench ``tau_body = [F; T]`` (body axes, about the body origin CO, linear first; see
docs/conventions.md) is produced by N fixed thrusters: ``tau_body = B u`` with the (6, N)
allocation matrix ``B`` and the thrust vector ``u`` (N). ``allocate`` inverts this map every
control period (weighted pseudo-inverse with saturation redistribution, compiled);
``thruster_rates`` is the first-order lag between commanded and produced thrust, called inside
the plant's compiled derivative.

References: T. I. Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control (2011),
section 12.3 (control allocation); M. Bodson, "Evaluation of optimization methods for control
allocation", J. Guidance, Control, and Dynamics 25(4), 2002 (the redistributed pseudo-inverse).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ThrusterLayout:
    """Fixed thrusters on the vehicle hull (body frame, origin at CO).

    Arrays are stored as read-only float64 copies (the bool mask as a read-only bool array).
    Equality is identity (``eq=False``): compare the arrays with numpy when needed.

    Attributes:
        positions_body_m: (N, 3) thruster positions in {B}, m.
        directions_body: (N, 3) unit thrust directions in {B} (direction of positive thrust).
        thrust_min_N: (N,) lower thrust limits, N (negative = reverse thrust).
        thrust_max_N: (N,) upper thrust limits, N.
        time_constant_s: first-order lag between commanded and produced thrust, s (> 0).
        names: (N,) thruster names.
        actuated_dofs: (6,) bools, the body DoFs (surge, sway, heave, roll, pitch, yaw) the
            layout is meant to control; the allocator ignores the demand on the others.
    """

    positions_body_m: np.ndarray
    directions_body: np.ndarray
    thrust_min_N: np.ndarray
    thrust_max_N: np.ndarray
    time_constant_s: float
    names: tuple[str, ...]
    actuated_dofs: np.ndarray = field(default_factory=lambda: np.ones(6, dtype=bool))

    def __post_init__(self) -> None:
        pos = _readonly(self.positions_body_m)
        dirs = _readonly(self.directions_body)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
            raise ValueError(f"positions_body_m must be (N, 3), got {pos.shape}")
        n = pos.shape[0]
        names = tuple(str(s) for s in self.names)
        if len(names) != n:
            raise ValueError(f"names has {len(names)} entries for {n} thrusters")
        if dirs.shape != (n, 3):
            raise ValueError(f"directions_body must be ({n}, 3), got {dirs.shape}")
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(dirs))):
            raise ValueError("thruster positions and directions must be finite")
        for j in range(n):
            norm = float(np.linalg.norm(dirs[j]))
            if abs(norm - 1.0) > 1e-9:
                raise ValueError(
                    f"thruster {names[j]!r}: direction {dirs[j].tolist()} has norm {norm!r}, "
                    "expected a unit vector (within 1e-9)"
                )
        u_min = _readonly(self.thrust_min_N)
        u_max = _readonly(self.thrust_max_N)
        if u_min.shape != (n,) or u_max.shape != (n,):
            raise ValueError(f"thrust_min_N and thrust_max_N must be ({n},)")
        if not (np.all(np.isfinite(u_min)) and np.all(np.isfinite(u_max))):
            raise ValueError("thrust limits must be finite")
        for j in range(n):
            if u_min[j] > u_max[j]:
                raise ValueError(
                    f"thruster {names[j]!r}: thrust_min_N {u_min[j]} > thrust_max_N {u_max[j]}"
                )
        t_c = float(self.time_constant_s)
        if not (math.isfinite(t_c) and t_c > 0.0):
            raise ValueError(f"time_constant_s must be finite and > 0, got {t_c}")
        act = np.array(self.actuated_dofs, dtype=bool, copy=True)
        if act.shape != (6,):
            raise ValueError(f"actuated_dofs must be (6,), got {act.shape}")
        act.setflags(write=False)
        for name, value in (
            ("positions_body_m", pos),
            ("directions_body", dirs),
            ("thrust_min_N", u_min),
            ("thrust_max_N", u_max),
            ("time_constant_s", t_c),
            ("names", names),
            ("actuated_dofs", act),
        ):
            object.__setattr__(self, name, value)

    @property
    def n_thrusters(self) -> int:
        return int(self.positions_body_m.shape[0])

    @property
    def actuated_mask(self) -> np.ndarray:
        """(6,) float 0/1 mask of ``actuated_dofs``, the form ``allocate`` takes."""
        return self.actuated_dofs.astype(np.float64)


def allocation_matrix(layout: ThrusterLayout) -> np.ndarray:
    """(6, N) matrix B with tau_body = B u: column j = [d_j; r_j x d_j] (about CO)."""
    d = layout.directions_body
    r = layout.positions_body_m
    return np.ascontiguousarray(np.vstack((d.T, np.cross(r, d).T)))


# ---------------------------------------------------------------------------------------------
# Compiled kernels


@njit(cache=True)
def _jacobi_eig6(G, V):
    """In place: cyclic Jacobi eigen-decomposition of the symmetric 6x6 G.

    On return G's diagonal holds the eigenvalues and V their eigenvectors (columns). Fixed
    size, no allocation; Jacobi is accurate to ~eps * ||G|| even for the exactly singular G
    that masked rows and frozen columns produce.
    """
    n = 6
    for i in range(n):
        for j in range(n):
            V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(30):
        off = 0.0
        diag = 0.0
        for p in range(n):
            diag += G[p, p] * G[p, p]
            for q in range(p + 1, n):
                off += G[p, q] * G[p, q]
        if off <= 1e-32 * diag or off == 0.0:
            return
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = G[p, q]
                if apq == 0.0:
                    continue
                theta = (G[q, q] - G[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                # G <- J^T G J with J the (p, q) rotation [[c, s], [-s, c]]
                for k in range(n):
                    gkp = G[k, p]
                    gkq = G[k, q]
                    G[k, p] = c * gkp - s * gkq
                    G[k, q] = s * gkp + c * gkq
                for k in range(n):
                    gpk = G[p, k]
                    gqk = G[q, k]
                    G[p, k] = c * gpk - s * gqk
                    G[q, k] = s * gpk + c * gqk
                for k in range(n):
                    vkp = V[k, p]
                    vkq = V[k, q]
                    V[k, p] = c * vkp - s * vkq
                    V[k, q] = s * vkp + c * vkq


@njit(cache=True)
def _min_norm_solve(A, r, G, V, y, x):
    """x = A^T (A A^T)^+ r, the minimum-norm least-squares solution of A x = r (A is 6 x N)."""
    n = A.shape[1]
    for i in range(6):
        for k in range(6):
            acc = 0.0
            for j in range(n):
                acc += A[i, j] * A[k, j]
            G[i, k] = acc
    _jacobi_eig6(G, V)
    lam_max = 0.0
    for i in range(6):
        if G[i, i] > lam_max:
            lam_max = G[i, i]
    # Eigenvalues are sigma^2 of A: 1e-12 keeps directions down to sigma_min/sigma_max = 1e-6,
    # far above the ~1e-16 rounding left on the exactly-zero ones.
    tol = 1e-12 * lam_max
    for i in range(6):
        y[i] = 0.0
    for m in range(6):
        lam = G[m, m]
        if lam > tol and lam > 0.0:
            proj = 0.0
            for i in range(6):
                proj += V[i, m] * r[i]
            proj /= lam
            for i in range(6):
                y[i] += proj * V[i, m]
    for j in range(n):
        acc = 0.0
        for i in range(6):
            acc += A[i, j] * y[i]
        x[j] = acc


@njit(cache=True)
def _clip(u, u_min, u_max):
    for j in range(u.shape[0]):
        if u[j] > u_max[j]:
            u[j] = u_max[j]
        elif u[j] < u_min[j]:
            u[j] = u_min[j]


@njit(cache=True)
def _actuated_err2(tau, B, u, mask):
    """|mask * (tau - B u)|^2."""
    e = 0.0
    for i in range(6):
        w = 0.0
        for j in range(B.shape[1]):
            w += B[i, j] * u[j]
        e += mask[i] * (tau[i] - w) ** 2
    return e


@njit(cache=True)
def allocate(tau_body, B, weights, u_min, u_max, actuated):
    """Thrusts u (N,) that produce tau_body (6,) on the actuated rows, within [u_min, u_max].

    Weighted pseudo-inverse u = W^-1 B_a^T (B_a W^-1 B_a^T)^+ tau_a (W = diag(weights): a
    heavier weight means a thruster is used less; B_a, tau_a the rows with actuated = 1), with
    saturation handled by redistribution (Bodson's redistributed pseudo-inverse): thrusters
    whose solution leaves [u_min, u_max] are frozen at the limit they crossed and the remaining
    demand is re-solved with the free ones, at most N times. When the demand is infeasible the
    result is clipped into the limits and is as close as the method gets (not the optimum of a
    constrained least-squares problem). After a redistribution the result is compared with
    two fallbacks, the uniformly scaled unconstrained solution (which keeps the demanded
    direction) and the clipped one, and the one with the smallest actuated-wrench error
    |tau_a - B_a u| is returned: never worse than bare clipping of the same weighted
    pseudo-inverse, and (for u_min < 0 < u_max and B_a of full row rank) the produced wrench
    has a positive dot product with any nonzero demand.

    Arguments are float64 arrays: tau_body (6,), B (6, N), weights (N,) > 0, u_min (N,),
    u_max (N,), actuated (6,) 0/1 mask. Any NaN/inf entry, a non-positive weight or
    u_min > u_max returns zeros (the caller reports it). Never returns NaN otherwise.
    """
    n = B.shape[1]
    u = np.zeros(n)
    for i in range(6):
        if not (math.isfinite(tau_body[i]) and math.isfinite(actuated[i])):
            return u
        for j in range(n):
            if not math.isfinite(B[i, j]):
                return u
    for j in range(n):
        if not (math.isfinite(weights[j]) and weights[j] > 0.0):
            return u
        if not (math.isfinite(u_min[j]) and math.isfinite(u_max[j]) and u_min[j] <= u_max[j]):
            return u

    sqrt_winv = np.empty(n)
    for j in range(n):
        sqrt_winv[j] = 1.0 / math.sqrt(weights[j])
    free = np.ones(n, dtype=np.bool_)
    A = np.empty((6, n))
    G = np.empty((6, 6))
    V = np.empty((6, 6))
    r = np.empty(6)
    y = np.empty(6)
    x = np.empty(n)
    mask = np.empty(6)
    for i in range(6):
        mask[i] = 1.0 if actuated[i] > 0.5 else 0.0

    u0 = np.empty(n)  # the unconstrained solution, for the fallbacks
    redistributed = False
    for _it in range(n + 1):
        # Residual demand on the actuated rows after the frozen thrusters' share.
        for i in range(6):
            acc = tau_body[i]
            for j in range(n):
                if not free[j]:
                    acc -= B[i, j] * u[j]
            r[i] = mask[i] * acc
        # A = mask * B * W^-1/2 restricted to the free thrusters (frozen columns zeroed).
        for i in range(6):
            for j in range(n):
                A[i, j] = mask[i] * B[i, j] * sqrt_winv[j] if free[j] else 0.0
        _min_norm_solve(A, r, G, V, y, x)
        if _it == 0:
            for j in range(n):
                u0[j] = sqrt_winv[j] * x[j]
        saturated_any = False
        n_free = 0
        for j in range(n):
            if free[j]:
                uj = sqrt_winv[j] * x[j]
                if uj > u_max[j]:
                    u[j] = u_max[j]
                    free[j] = False
                    saturated_any = True
                elif uj < u_min[j]:
                    u[j] = u_min[j]
                    free[j] = False
                    saturated_any = True
                else:
                    u[j] = uj
                    n_free += 1
        if not saturated_any:
            break
        redistributed = True
        if n_free == 0:
            break
    # Each pass freezes at least one thruster, so the loop ends with every free thruster
    # inside its limits; the clip is a safety net against rounding.
    _clip(u, u_min, u_max)
    if redistributed:
        # Redistribution fits each residual in the least-squares sense and can trade a whole
        # DoF away (e.g. all surge for sway), and now and then ends worse than bare clipping.
        # Two cheap fallbacks: the scaled unconstrained solution s u0 (keeps the demanded
        # direction exactly) and the clipped one. Keep whichever leaves the smallest
        # actuated-wrench error: never worse than clipping, and |tau - B u| <= (1 - s)|tau|,
        # so for s > 0 the produced wrench has a positive dot product with the demand.
        e_best = _actuated_err2(tau_body, B, u, mask)
        s = 1.0
        for j in range(n):
            if u0[j] > u_max[j]:
                s = min(s, max(u_max[j], 0.0) / u0[j])
            elif u0[j] < u_min[j]:
                s = min(s, min(u_min[j], 0.0) / u0[j])
        for candidate in range(2):
            for j in range(n):
                x[j] = s * u0[j] if candidate == 0 else u0[j]
            _clip(x, u_min, u_max)
            e = _actuated_err2(tau_body, B, x, mask)
            if e < e_best:
                e_best = e
                for j in range(n):
                    u[j] = x[j]
    return u


@njit(cache=True)
def thruster_rates(u_cmd_N, u_N, time_constant_s):
    """du/dt of the first-order thruster lag T du/dt = u_cmd - u (time_constant_s > 0)."""
    return (u_cmd_N - u_N) / time_constant_s


# ---------------------------------------------------------------------------------------------
# Layouts

_C45 = math.sqrt(0.5)  # cos 45 deg = sin 45 deg


def paper_auv_layout() -> ThrusterLayout:
    """The paper's simulated AUV (table 1: 0.64 m x 0.24 m x 0.25 m, 12 kg), fully actuated.

    The paper gives no thruster layout (its model takes tau at the thruster level directly).
    Ours: the widely used vectored 8-thruster frame (BlueROV2 Heavy style) fitted inside the
    table-1 box (half extents 0.32 x 0.12 x 0.125 m): 4 horizontal thrusters at the corners at
    +-45 deg (surge, sway, yaw) at CO height, 4 vertical thrusters at the corners above CO
    (heave, roll, pitch). The positions are our choice, not a measured vehicle.
    """
    # Horizontal thrusters: x = +-0.22 m (0.10 m inside the 0.32 m half length, room for the
    # bow arm base at x = 0.32), y = +-0.08 m (0.04 m inside the 0.12 m half width, a ~7 cm
    # thruster radius), z = 0 (at CO height: no roll/pitch coupling from surge/sway).
    xh, yh, zh = 0.22, 0.08, 0.0
    # Vertical thrusters: x = +-0.15 m, y = +-0.08 m, z = -0.08 m (in the upper part of the
    # 0.125 m half height; z does not enter a vertical thruster's moment r x e_z).
    xv, yv, zv = 0.15, 0.08, -0.08
    positions = (
        (xh, yh, zh),  # front starboard
        (xh, -yh, zh),  # front port
        (-xh, yh, zh),  # aft starboard
        (-xh, -yh, zh),  # aft port
        (xv, yv, zv),
        (xv, -yv, zv),
        (-xv, yv, zv),
        (-xv, -yv, zv),
    )
    # Thrust lines at 45 deg, tangential-ish so that each has the yaw arm (x + y)/sqrt(2) =
    # 0.21 m: surge (+,+,+,+), sway (-,+,+,-) and yaw (-,+,-,+) columns are orthogonal.
    directions = (
        (_C45, -_C45, 0.0),
        (_C45, _C45, 0.0),
        (_C45, _C45, 0.0),
        (_C45, -_C45, 0.0),
        (0.0, 0.0, 1.0),  # vertical thrusters push down (+z body) for positive thrust
        (0.0, 0.0, 1.0),
        (0.0, 0.0, 1.0),
        (0.0, 0.0, 1.0),
    )
    # +-20 N each (our choice): 4 x 20 x cos45 = 57 N surge, 80 N heave, far above the 4-5 N
    # contact force plus the drag of a 0.1 m/s current on this hull (0.5 rho Cd A v^2 with
    # rho = 1025, Cd ~ 1, A = 0.64 x 0.25 m^2 side-on: ~0.8 N), so the contact task runs well
    # inside the limits with margin for transients.
    n = len(positions)
    return ThrusterLayout(
        positions_body_m=np.array(positions),
        directions_body=np.array(directions),
        thrust_min_N=np.full(n, -20.0),
        thrust_max_N=np.full(n, 20.0),
        # 0.05 s: a typical small brushless thruster's speed-loop response (our choice).
        time_constant_s=0.05,
        names=("h_fs", "h_fp", "h_as", "h_ap", "v_fs", "v_fp", "v_as", "v_ap"),
        actuated_dofs=np.ones(6, dtype=bool),
    )


def tank_layout() -> ThrusterLayout:
    """The paper's section 4.2 vehicle: a Seabotix LBV-class 4-thruster ROV.

    Actuated in surge, sway, heave and yaw; roll and pitch are passive (metacentric
    restoring). Hull about 0.53 x 0.245 x 0.254 m (public LBV150-class figures). The thruster
    positions are approximate, read off the class's general arrangement: tune them to your rig.
    """
    positions = (
        # Two aft horizontal thrusters, forward pointing: surge, and yaw from their +-0.09 m
        # lateral offset (inside the 0.1225 m half width); at CO height, so no pitch moment.
        (-0.20, 0.09, 0.0),
        (-0.20, -0.09, 0.0),
        # Lateral thruster on the centre line, 0.03 m below CO (approximate): sway excites a
        # small roll moment (-0.03 N m per N) that the passive roll stiffness takes.
        (0.05, 0.0, 0.03),
        # Vertical thruster on the vertical through CO (near the CG): r x e_z = 0, so heave
        # excites neither roll nor pitch.
        (0.0, 0.0, -0.06),
    )
    directions = (
        (1.0, 0.0, 0.0),
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
    )
    n = len(positions)
    # About +-25 N per thruster: approximate, public LBV150-class figures, rounded (the real
    # reverse thrust is lower than forward): tune to your rig.
    return ThrusterLayout(
        positions_body_m=np.array(positions),
        directions_body=np.array(directions),
        thrust_min_N=np.full(n, -25.0),
        thrust_max_N=np.full(n, 25.0),
        # 0.08 s: slower than the paper-auv thrusters (larger brushed propulsors; our estimate).
        time_constant_s=0.08,
        names=("h_aft_stbd", "h_aft_port", "lateral", "vertical"),
        # surge, sway, heave, roll, pitch, yaw
        actuated_dofs=np.array([True, True, True, False, False, True]),
    )
