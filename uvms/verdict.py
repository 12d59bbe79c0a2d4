"""The judge of a run: true errors and envelopes from the scenario alone, and the verdict.

"Held" means the *true* signals stayed strictly inside envelopes computed from the scenario alone
(eqs. 11-12 with the scenario's [performance] settings, from t = 0), at every logged sample, the
true force stayed inside (force_min_N, force_max_N), and nothing latched a breach (the
controller's own level-II check included). Nothing here reads the controller's telemetry to
build a bound, so a wrong controller cannot widen its own judge.

- :func:`true_errors`: e(t) of eq. 8 from the plant's state and contact, for many samples (the
  offline loop's table, the live Truth topic and e(0) of the design all use it).
- :func:`level1_envelopes`: rho_i(t), lo_i(t) = -M_lower_i rho_i(t), hi_i(t) = M_upper_i rho_i(t).
- :func:`envelope_violations`: the first sample per channel where e_i is not inside (lo_i, hi_i).
"""

from __future__ import annotations

import numpy as np

from uvms.controller.kinematics import tool_rotations_body
from uvms.controller.performance import rho as rho_eq12
from uvms.core.channels import CHANNELS
from uvms.core.rotations import quats_to_rots
from uvms.sim.state import state_layout

__all__ = ["true_errors", "level1_envelopes", "envelope_violations", "judge"]


def true_errors(X, contacts, f_d_N, p_d_m, R_world_desired, kin, n_joints: int):
    """e (n, 6) = [e_f, e_y, e_z, e_o1..3] of eq. 8 and R_world_body (n, 3, 3), from the truth.

    ``X`` (n, n_state) plant states, ``contacts`` (n, >= 7) the plant's contact records
    ([f_N, ..., p_world_tool_m (3) at 4:7]), ``f_d_N`` (n,), ``p_d_m`` (n, 2) and
    ``R_world_desired`` (n, 3, 3) the references. e_o is eq. 8c on the true tool attitude:
    e_o = (n_e x n_d + o_e x o_d + a_e x a_d) / 2 over the columns of R_e and R_d.
    """
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    Cn = np.atleast_2d(np.asarray(contacts, dtype=np.float64))
    p_d = np.atleast_2d(np.asarray(p_d_m, dtype=np.float64))
    Rd = np.asarray(R_world_desired, dtype=np.float64).reshape(-1, 3, 3)
    L = state_layout(n_joints)
    R_wb = quats_to_rots(X[:, L.q])
    R_bt = tool_rotations_body(kin, X[:, L.qj])
    R_e = R_wb @ R_bt
    e = np.empty((len(X), 6))
    e[:, 0] = Cn[:, 0] - np.asarray(f_d_N, dtype=np.float64)
    e[:, 1] = Cn[:, 5] - p_d[:, 0]
    e[:, 2] = Cn[:, 6] - p_d[:, 1]
    e[:, 3:6] = 0.5 * sum(np.cross(R_e[:, :, j], Rd[:, :, j]) for j in range(3))
    return e, R_wb


def level1_envelopes(performance, t_s):
    """(rho, lo, hi), each (n, 6), of eqs. 11-12 at times ``t_s`` (n,) from the scenario's
    ``[performance]`` section alone (channels f, y, z, o1, o2, o3; o1..o3 share ``orientation``)."""
    t = np.asarray(t_s, dtype=np.float64)
    chans = (performance.force, performance.position, performance.position,
             performance.orientation, performance.orientation, performance.orientation)
    Ml = np.array([c.M_lower for c in chans])
    Mu = np.array([c.M_upper for c in chans])
    ri = np.array([c.rho_inf for c in chans])
    dec = np.array([c.decay for c in chans])
    rho = np.asarray(rho_eq12(t[:, None], Ml, Mu, ri, dec)).reshape(len(t), 6)
    return rho, -Ml * rho, Mu * rho


def envelope_violations(run) -> list[dict]:
    """The eq. 11 inequalities on logged true errors: every sample where some e_i is not
    strictly inside (lo_i, hi_i); returns the first violation per channel, earliest first.
    ``run``: a RunData or its columns (a mapping of column name to array)."""
    columns = getattr(run, "columns", run)
    out = []
    for c in CHANNELS:
        e = columns[f"e_{c}"]
        lo = columns[f"lo_{c}"]
        hi = columns[f"hi_{c}"]
        bad = ~((e > lo) & (e < hi))
        if np.any(bad):
            i = int(np.argmax(bad))
            out.append({"channel": c, "t_s": float(columns["t_s"][i]), "e": float(e[i]),
                        "lo": float(lo[i]), "hi": float(hi[i])})
    return sorted(out, key=lambda d: d["t_s"])


def judge(columns, events, force_min_N: float, force_max_N: float, completed: bool = True) -> dict:
    """The verdict of a run's table: ``ok`` and the reasons it is not.

    ``ok`` needs all of: the run completed; no breach latched (a breach event, or any row whose
    ``breach`` column is 1: a breach latched at initialisation raises no event of its own); every
    true error strictly inside its scenario envelope at every row; the true force strictly inside
    (force_min_N, force_max_N) at every row (``force_inside_bounds``); no loss of contact.
    """
    f = columns["f_N"]
    first = next((e for e in events if e["kind"] == "breach"), None)
    first_breach = None
    if first is not None:
        first_breach = {"t_s": first["t_s"], "channel": first["text"].split()[2], "text": first["text"]}
    latched = np.asarray(columns["breach"]) > 0.5
    if first_breach is None and np.any(latched):
        i = int(np.argmax(latched))
        t_b = float(columns["t_s"][i])
        first_breach = {"t_s": t_b, "channel": "unknown",
                        "text": f"breach latched at t = {t_b:.3f} s with no breach event"}
    viol = envelope_violations(columns)
    contact_lost = bool(np.any(f <= 0.0))
    inside = bool(np.all((f > force_min_N) & (f < force_max_N)))
    ok = completed and first_breach is None and not viol and not contact_lost and inside
    return {"ok": bool(ok), "first_breach": first_breach, "envelope_violations": viol,
            "contact_lost": contact_lost, "force_inside_bounds": inside}
