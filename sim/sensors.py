"""Measurement models: what the controller sees of the plant's true signals.

The paper (section 4.1) adds "bounded measurement noise of normal distribution with 5% standard
deviation"; its tank (section 4.2) measures the contact force as the sum of 4 load cells at the
panel's corners. Two force sensors are modelled: a wrist force sensor on the tool ("wrist") and
the panel's 4 load cells ("loadcells"). Noise choices:

- Forces and velocities get multiplicative noise y = x (1 + s n), s = ``relative_std``: the
  paper's "5 % standard deviation" is relative to the signal.
- Positions, attitude and joint angles get absolute noise: a relative error on a position
  depends on where the world origin happens to be, so it would be meaningless there.
- "Bounded": every normal draw n is truncated at +-``truncate_sigma`` (3 by default) by
  rejection, so no sample lies beyond truncate_sigma standard deviations. ``relative_std`` (and
  the other stds) are the parent normal's; the truncated draws' std is slightly smaller
  (0.98658 of it at 3 sigma, see ``truncated_normal_std``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numba as nb
import numpy as np

from uvms.core.memo import IdentityMemo
from uvms.sim.faults import NO_FAULTS, FaultHold, FaultPlan, fault_measurement

SENSOR_KINDS = ("wrist", "loadcells")


@dataclass(frozen=True)
class NoiseParams:
    """Sensor noise and electronics. All zero / inf (the defaults) is an ideal sensor.

    Attributes:
        relative_std: multiplicative Gaussian std on force and velocity signals (-), y = x(1+s n).
        position_std_m: absolute Gaussian std on each vehicle position component, m.
        attitude_std_rad: std of each component of a small random rotation vector applied to
            the vehicle attitude (in body axes), rad.
        joint_std_rad: absolute Gaussian std on each joint angle, rad.
        force_bias_N: constant bias on the measured normal force, N (split as bias/4 per load
            cell).
        force_lowpass_hz: cut-off of the force sensor's first-order anti-alias filter, Hz
            (0 = no filter).
        force_range_N: force saturation, N: +-range per wrist axis, +-range/4 per load cell
            (inf = none).
        truncate_sigma: the normal draws are truncated at +-truncate_sigma (the paper's
            "bounded" noise), in standard deviations (> 0).
        faults: the injected sensor faults (sim/faults.py; its thruster and joint faults are
            the plant step's and ignored here), applied to each measurement at its time.
    """

    relative_std: float = 0.0
    position_std_m: float = 0.0
    attitude_std_rad: float = 0.0
    joint_std_rad: float = 0.0
    force_bias_N: float = 0.0
    force_lowpass_hz: float = 0.0
    force_range_N: float = math.inf
    truncate_sigma: float = 3.0
    faults: FaultPlan = NO_FAULTS

    def __post_init__(self) -> None:
        for name in (
            "relative_std",
            "position_std_m",
            "attitude_std_rad",
            "joint_std_rad",
            "force_lowpass_hz",
        ):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
            object.__setattr__(self, name, value)
        bias = float(self.force_bias_N)
        if not math.isfinite(bias):
            raise ValueError(f"force_bias_N must be finite, got {bias}")
        object.__setattr__(self, "force_bias_N", bias)
        rng_n = float(self.force_range_N)
        if math.isnan(rng_n) or rng_n <= 0.0:
            raise ValueError(f"force_range_N must be > 0 (inf = no saturation), got {rng_n}")
        object.__setattr__(self, "force_range_N", rng_n)
        c = float(self.truncate_sigma)
        if not (math.isfinite(c) and c > 0.0):
            raise ValueError(f"truncate_sigma must be finite and > 0, got {c}")
        object.__setattr__(self, "truncate_sigma", c)


_DEFAULT_CORNERS = ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))


@dataclass(frozen=True)
class LoadCellLayout:
    """The 4 load cells under the panel's corners.

    Attributes:
        corners_yz_m: 4 corner positions (y, z) on the panel, world axes, m, in cell order. They
            must form an axis-aligned rectangle. Default: a 1.0 m x 1.0 m panel centred at the
            world origin (our choice; the paper does not give the panel's size).
    """

    corners_yz_m: tuple[tuple[float, float], ...] = _DEFAULT_CORNERS

    def __post_init__(self) -> None:
        c = np.asarray(self.corners_yz_m, dtype=float)
        if c.shape != (4, 2) or not np.all(np.isfinite(c)):
            raise ValueError(
                f"corners_yz_m must be 4 finite (y, z) pairs, got {self.corners_yz_m!r}"
            )
        ys = sorted(set(c[:, 0].tolist()))
        zs = sorted(set(c[:, 1].tolist()))
        corners = {(float(y), float(z)) for y, z in c}
        if len(ys) != 2 or len(zs) != 2 or corners != {(y, z) for y in ys for z in zs}:
            raise ValueError(
                f"corners_yz_m must be the 4 corners of an axis-aligned rectangle, got {c.tolist()}"
            )
        object.__setattr__(self, "corners_yz_m", tuple((float(y), float(z)) for y, z in c))


def loadcell_forces(f_normal_N: float, contact_yz_m, layout: LoadCellLayout) -> np.ndarray:
    """(4,) corner forces, N, of a normal point load f_normal_N at contact_yz_m on the panel.

    A rigid plate on 4 supports is statically indeterminate (3 equilibrium equations, 4
    unknowns). The bilinear split used here is statically consistent: the forces sum to f and
    their moments about the panel centre equal the load's, and a load on a corner goes entirely
    to that cell. (A rigid plate on 4 equal springs differs from it by a self-equilibrated
    +-+- pattern that sums to zero: the total, which is what the controller uses, is the same.)
    A contact point outside the panel is clamped to its edge (the plant's contact model decides
    whether there is contact at all; this only distributes the load).
    """
    return loadcell_kernel(float(f_normal_N), np.asarray(contact_yz_m, dtype=float), _corners(layout))


@functools.lru_cache(maxsize=16)
def _corners(layout: LoadCellLayout) -> np.ndarray:
    c = np.array(layout.corners_yz_m, dtype=float)
    c.setflags(write=False)
    return c


@nb.njit(cache=True)
def loadcell_kernel(f, contact_yz, corners):
    """(4,) corner forces of a normal point load ``f`` at ``contact_yz``: see ``loadcell_forces``."""
    y0, y1 = min(corners[:, 0]), max(corners[:, 0])
    z0, z1 = min(corners[:, 1]), max(corners[:, 1])
    y = min(max(contact_yz[0], y0), y1)
    z = min(max(contact_yz[1], z0), z1)
    s = (y - y0) / (y1 - y0)
    t = (z - z0) / (z1 - z0)
    out = np.empty(4)
    for i in range(4):
        out[i] = f * (s if corners[i, 0] == y1 else 1.0 - s) * (t if corners[i, 1] == z1 else 1.0 - t)
    return out


@dataclass(frozen=True, eq=False)
class TrueSignals:
    """The plant's true signals at one instant (equality is identity: it holds arrays).

    Attributes:
        t_s: time, s.
        p_world_vehicle_m: (3,) vehicle CO position in {I}, m.
        q_world_vehicle: (4,) unit quaternion [w, x, y, z], body to world.
        nu_body: (6,) vehicle twist [u, v, w, p, q, r] in {B}, m/s and rad/s.
        q_joints_rad: (n,) joint angles, rad.
        qd_joints_radps: (n,) joint rates, rad/s.
        f_contact_N: normal contact force on the panel, N (>= 0; positive pushing into it).
        contact_yz_m: (2,) where the tool touches the panel, world (y, z), m.
        f_tool_N: (3,) contact force acting on the tool (from the panel), world axes, N. Pushing
            into the panel gives f_tool_N[0] = -f_contact_N (plus friction along y, z).
    """

    t_s: float
    p_world_vehicle_m: np.ndarray
    q_world_vehicle: np.ndarray
    nu_body: np.ndarray
    q_joints_rad: np.ndarray
    qd_joints_radps: np.ndarray
    f_contact_N: float
    contact_yz_m: np.ndarray
    f_tool_N: np.ndarray


@dataclass(frozen=True, eq=False)
class Measurement:
    """What the sensors report (same frames and units as TrueSignals).

    Attributes:
        f_meas_N: measured normal force on the panel, N (wrist: the tool's force on the panel
            along +x; loadcells: the sum of the 4 cells).
        f_cells_N: (4,) the individual load-cell readings, N, or None for the wrist sensor.
    """

    t_s: float
    p_world_vehicle_m: np.ndarray
    q_world_vehicle: np.ndarray
    nu_body: np.ndarray
    q_joints_rad: np.ndarray
    qd_joints_radps: np.ndarray
    f_meas_N: float
    f_cells_N: np.ndarray | None


@dataclass(frozen=True, eq=False)
class SensorState:
    """Force low-pass filter states (unsaturated filter outputs), N.

    Attributes:
        wrist_filter_N: (3,) wrist channels: the tool's force on the panel, world axes.
        cells_filter_N: (4,) load cells.
    """

    wrist_filter_N: np.ndarray = field(default_factory=lambda: np.zeros(3))
    cells_filter_N: np.ndarray = field(default_factory=lambda: np.zeros(4))
    #: what the sensor faults remember (sim/faults.py FaultHold; None: nothing yet)
    fault_hold: FaultHold | None = None


def truncated_normal_std(c: float) -> float:
    """Std of the standard normal truncated at +-c: sqrt(1 - 2 c phi(c) / (2 Phi(c) - 1))."""
    pdf = math.exp(-0.5 * c * c) / math.sqrt(2.0 * math.pi)
    mass = math.erf(c / math.sqrt(2.0))  # 2 Phi(c) - 1
    return math.sqrt(1.0 - 2.0 * c * pdf / mass)


@nb.njit(cache=True)
def truncated_normal_kernel(rng, size, c):
    """Standard normal draws truncated at +-c by rejection (exact truncated distribution): each
    draw beyond c is drawn again, in order, from the same stream (numba's Generator is NumPy's,
    bit for bit, and shares its state)."""
    n = rng.standard_normal(size)
    while size:
        bad = 0
        for i in range(size):
            if abs(n[i]) > c:
                bad += 1
        if bad == 0:
            break
        fresh = rng.standard_normal(bad)
        j = 0
        for i in range(size):
            if abs(n[i]) > c:
                n[i] = fresh[j]
                j += 1
    return n


@nb.njit(cache=True)
def perturb_quat_kernel(q, v):
    """q exp(v): q (scalar first) turned by the small rotation vector v (body axes)."""
    vx, vy, vz = v[0], v[1], v[2]
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    if angle == 0.0:
        return q.copy()
    bw = math.cos(0.5 * angle)
    k = math.sin(0.5 * angle) / angle
    bx, by, bz = k * vx, k * vy, k * vz
    aw, ax, ay, az = q[0], q[1], q[2], q[3]
    out = np.empty(4)  # Hamilton product q b
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def _wrist_true_N(true: TrueSignals, params: NoiseParams) -> np.ndarray:
    """The tool's force on the panel (Newton 3: minus the force on the tool), bias on +x."""
    g = -np.asarray(true.f_tool_N, dtype=float)
    g[0] += params.force_bias_N
    return g


def _cells_true_N(true: TrueSignals, params: NoiseParams, layout: LoadCellLayout) -> np.ndarray:
    cells = loadcell_forces(float(true.f_contact_N), true.contact_yz_m, layout)
    return cells + 0.25 * params.force_bias_N


def initial_sensor_state(
    true: TrueSignals, params: NoiseParams, layout: LoadCellLayout = LoadCellLayout()
) -> SensorState:
    """Filters start at the noise-free reading of ``true`` (bias included): no start-up
    transient."""
    return SensorState(
        wrist_filter_N=_wrist_true_N(true, params),
        cells_filter_N=_cells_true_N(true, params, layout),
    )


#: the packed NoiseParams of ``measure_kernel`` (offsets of its ``nz``)
NZ_REL, NZ_POS, NZ_ATT, NZ_JOINT, NZ_BIAS, NZ_FC, NZ_RANGE, NZ_TRUNC = range(8)


_PACKED = IdentityMemo()


def noise_vector(params: NoiseParams) -> np.ndarray:
    """``params`` packed for ``measure_kernel`` (``NZ_*`` offsets; its faults are not in it)."""
    return _PACKED(params, _pack_noise)


def _pack_noise(params: NoiseParams) -> np.ndarray:
    v = np.array([params.relative_std, params.position_std_m, params.attitude_std_rad, params.joint_std_rad,
                  params.force_bias_N, params.force_lowpass_hz, params.force_range_N, params.truncate_sigma])
    v.setflags(write=False)
    return v


@nb.njit(cache=True)
def _lowpass(y_prev, x, fc_hz, dt_s):
    """Exact discretisation of a first-order low-pass held over dt: alpha = 1 - exp(-2 pi fc dt).

    fc = 0 is a pass-through (returns x, bit for bit).
    """
    if fc_hz == 0.0:
        return x
    alpha = -math.expm1(-2.0 * math.pi * fc_hz * dt_s)
    return y_prev + alpha * (x - y_prev)


@nb.njit(cache=True)
def measure_kernel(loadcells, nz, corners, p, q, nu, qj, qdj, f_tool, f_contact, contact_yz, wrist_filt,
                   cells_filt, dt_s, rng):
    """One sample of the sensors (``measure``, whose doc has the model) on arrays: (p, q, nu, q_j,
    qd_j, f_meas, cells (4,; empty for the wrist), the wrist filter (3,), the cells' filter (4,))."""
    n_j = qj.shape[0]
    n_f = 4 if loadcells else 3
    s = nz[NZ_REL]
    # One block of draws per sample, in a fixed order: the stream depends only on the seed,
    # the joint count and the sensor kind, never on which noise levels are zero.
    d = truncated_normal_kernel(rng, 12 + 2 * n_j + n_f, nz[NZ_TRUNC])
    p_meas = p + nz[NZ_POS] * d[0:3]
    if nz[NZ_ATT] > 0.0:
        q_meas = perturb_quat_kernel(q, nz[NZ_ATT] * d[3:6])
        # a plain sum, not BLAS's dot: its rounding (FMA or not) depends on the machine's build
        norm = math.sqrt(q_meas[0] * q_meas[0] + q_meas[1] * q_meas[1] + q_meas[2] * q_meas[2]
                         + q_meas[3] * q_meas[3])
        q_meas = q_meas / norm if norm > 0.0 else q.copy()
    else:
        q_meas = q.copy()
    nu_meas = nu * (1.0 + s * d[6:12])
    qj_meas = qj + nz[NZ_JOINT] * d[12:12 + n_j]
    qdj_meas = qdj * (1.0 + s * d[12 + n_j:12 + 2 * n_j])
    d_f = d[12 + 2 * n_j:]
    fc = nz[NZ_FC]
    if not loadcells:
        g = -f_tool * (1.0 + s * d_f)
        g[0] += nz[NZ_BIAS]
        filt = _lowpass(wrist_filt, g, fc, dt_s)
        r = nz[NZ_RANGE]
        return (p_meas, q_meas, nu_meas, qj_meas, qdj_meas, min(max(filt[0], -r), r), np.empty(0), filt,
                cells_filt)
    cells = loadcell_kernel(f_contact, contact_yz, corners) * (1.0 + s * d_f) + 0.25 * nz[NZ_BIAS]
    filt = _lowpass(cells_filt, cells, fc, dt_s)
    r = 0.25 * nz[NZ_RANGE]
    cells_meas = filt.copy() if math.isinf(r) else np.minimum(np.maximum(filt, -r), r)
    f_meas = 0.0
    for i in range(4):
        f_meas += cells_meas[i]
    return p_meas, q_meas, nu_meas, qj_meas, qdj_meas, f_meas, cells_meas, wrist_filt, filt


def measure(
    true: TrueSignals,
    kind: str,
    params: NoiseParams,
    layout: LoadCellLayout,
    state: SensorState,
    dt_s: float,
    rng: np.random.Generator,
) -> tuple[Measurement, SensorState]:
    """One sample of the sensors, and the next sensor state.

    kind "wrist": the tool's force on the panel (minus f_tool_N), each world axis with
    relative noise, the bias on the normal (+x), the low-pass, saturation at +-force_range_N per
    axis; f_meas_N is the +x component. kind "loadcells": each cell with its own relative noise
    and bias/4, low-pass, saturation at +-force_range_N/4; f_meas_N is their sum (the paper's
    tank). Velocities get relative noise, pose and joints absolute noise (a body-axes rotation
    vector for the attitude, then renormalised; with attitude_std_rad = 0 the quaternion passes
    through untouched). dt_s is the time since the previous sample (the filter's step).
    """
    if kind not in SENSOR_KINDS:
        raise ValueError(f"kind must be one of {SENSOR_KINDS}, got {kind!r}")
    dt_s = float(dt_s)
    if not (math.isfinite(dt_s) and dt_s >= 0.0):
        raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    loadcells = kind == "loadcells"
    p_meas, q_meas, nu_meas, qj_meas, qdj_meas, f_meas, cells_meas, wrist, cells = measure_kernel(
        loadcells, noise_vector(params), _corners(layout), f64(true.p_world_vehicle_m), f64(true.q_world_vehicle),
        f64(true.nu_body), f64(true.q_joints_rad), f64(true.qd_joints_radps), f64(true.f_tool_N),
        float(true.f_contact_N), f64(true.contact_yz_m), f64(state.wrist_filter_N), f64(state.cells_filter_N),
        dt_s, rng)
    new_state = SensorState(wrist_filter_N=wrist, cells_filter_N=cells)
    if not loadcells:
        cells_meas = None
    meas = Measurement(
        t_s=true.t_s,
        p_world_vehicle_m=p_meas,
        q_world_vehicle=q_meas,
        nu_body=nu_meas,
        q_joints_rad=qj_meas,
        qd_joints_radps=qdj_meas,
        f_meas_N=float(f_meas),
        f_cells_N=cells_meas,
    )
    if params.faults.sensors:
        meas, held = fault_measurement(params.faults, meas, state.fault_hold)
        new_state = replace(new_state, fault_hold=held)
    return meas, new_state
