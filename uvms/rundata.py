"""What a run leaves behind, as data: the per-sample columns and the 3D snapshots.

The offline loop fills a :class:`RunData`; the writers (CSV, summary, Rerun recording, report
figures) only read it. Column names are the contract of README.md, Set up and run (``timeseries.parquet``,
``timeseries.csv``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: the six level-I channels of eq. 8, in the paper's order
from uvms.core.channels import CHANNELS


def column_names(n_zeta: int, n_joints: int, n_thrusters: int) -> list[str]:
    """Every column of ``timeseries.parquet`` (and ``timeseries.csv``), in order.

    Units: ``_N`` newtons, ``_m`` metres, ``_rad`` radians, ``_s`` seconds; the errors e_* and
    envelopes rho_*, lo_*, hi_* are in their channel's unit (N for f, m for y and z, and the
    dimensionless eq. 8c error for o1..o3); zeta entries are m/s or rad/s; tau_* are N, N m.
    ``lo_i = -M_lower_i rho_i`` and ``hi_i = M_upper_i rho_i`` are the eq. 11 bounds.
    """
    cols = ["t_s", "f_N", "f_meas_N", "f_filt_N", "f_d_N", "x_e_m", "y_e_m", "z_e_m", "y_d_m",
            "z_d_m"]
    cols += [f"e_{c}" for c in CHANNELS]
    cols += [f"rho_{c}" for c in CHANNELS]
    cols += [f"lo_{c}" for c in CHANNELS]
    cols += [f"hi_{c}" for c in CHANNELS]
    cols += [f"xi_{c}" for c in CHANNELS]
    cols += [f"e_zeta_{i + 1}" for i in range(n_zeta)]
    cols += [f"rho_zeta_{i + 1}" for i in range(n_zeta)]
    cols += [f"tau_{i + 1}" for i in range(n_zeta)]
    cols += [f"u_thr_{j + 1}_N" for j in range(n_thrusters)]
    cols += ["x_v_m", "y_v_m", "z_v_m", "roll_rad", "pitch_rad", "yaw_rad"]
    cols += [f"q_{j + 1}_rad" for j in range(n_joints)]
    cols += ["v_cx_mps", "v_cy_mps", "v_cz_mps", "breach", "mode"]
    return cols


@dataclass
class RunData:
    """A finished (or stopped) run.

    Attributes:
        columns: name -> (n_samples,) float array, names from :func:`column_names`.
        snapshot_t_s: (K,) times of the 3D snapshots (decimated, ~50 Hz).
        snapshot_frames_m: (K, nb + 1, 3) world positions of the vehicle CO, every joint frame
            origin and the tool (the arm's polyline), for drawing.
        snapshot_quat: (K, 4) vehicle attitude [w, x, y, z].
        snapshot_thrust_N: (K, n_thrusters) thrust of each thruster.
        geometry: static drawing data: ``hull_m`` (L, W, H), ``panel_x_m``, ``panel_size_m``
            (y, z extent), ``thruster_positions_body_m`` (N,3), ``thruster_directions_body`` (N,3),
            ``thrust_max_N`` (N,), ``link_diameter_m``.
        envelope: ``M_lower`` (6,), ``M_upper`` (6,), ``force_min_N``, ``force_max_N``.
        events: list of {"t_s", "kind", "text"} (breaches, mode changes).
        meta: scenario name, mode, sample period, wall time...
    """

    columns: dict[str, np.ndarray]
    snapshot_t_s: np.ndarray
    snapshot_frames_m: np.ndarray
    snapshot_quat: np.ndarray
    snapshot_thrust_N: np.ndarray
    geometry: dict
    envelope: dict
    events: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return int(self.columns["t_s"].shape[0])
