"""Typed, frozen, unit-documented parameters of the plant.

These are *physical* parameters, built by ``sim.presets`` (every number there cites its source);
user-facing scenario settings live in ``sim.config`` and are mapped onto these by the composition
root. Arrays are stored read-only so a parameter object can never change under a running model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uvms.sim.thrusters import ThrusterLayout


def _ro(a, shape=None) -> np.ndarray:
    arr = np.array(a, dtype=float)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"expected shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class EnvironmentParams:
    """Water and gravity."""

    rho_water_kgpm3: float = 1025.0  #: sea water density
    g_mps2: float = 9.81  #: gravity, along world +z (down)


@dataclass(frozen=True)
class VehicleParams:
    """The vehicle hull as one rigid body with hydrodynamic coefficients (Fossen 2011, ch. 6-8).

    Everything is in the body frame {B} about its origin CO (see docs/conventions.md).
    """

    name: str
    length_m: float
    width_m: float
    height_m: float
    mass_kg: float  #: dry mass (weight W = m g)
    r_cg_m: np.ndarray  #: centre of gravity in {B}
    r_cb_m: np.ndarray  #: centre of buoyancy in {B}
    volume_m3: float  #: displaced volume (buoyancy B = rho g V)
    inertia_cg_kgm2: np.ndarray  #: 3x3 rigid-body inertia about the CG
    added_mass: np.ndarray  #: 6x6 M_A about CO, linear first (positive definite)
    damping_linear: np.ndarray  #: (6,) linear damping, N/(m/s) and N m/(rad/s)
    damping_quadratic: np.ndarray  #: (6,) quadratic damping, N/(m/s)^2 and N m/(rad/s)^2

    def __post_init__(self):
        for name, shape in (("r_cg_m", (3,)), ("r_cb_m", (3,)), ("inertia_cg_kgm2", (3, 3)),
                            ("added_mass", (6, 6)), ("damping_linear", (6,)),
                            ("damping_quadratic", (6,))):
            object.__setattr__(self, name, _ro(getattr(self, name), shape))


@dataclass(frozen=True)
class LinkParams:
    """One arm link: its DH row (paper table 2), body and actuator.

    The link is a solid cylinder of ``diameter_m`` from the origin of DH frame i-1 to the origin
    of frame i (its length follows from the DH row); buoyancy acts at its centre.
    """

    d_m: float
    theta_offset_rad: float
    a_m: float
    alpha_rad: float
    mass_kg: float
    diameter_m: float
    armature_kgm2: float  #: reflected rotor inertia n^2 J_rotor, added to the joint's diagonal
    viscous_Nms: float  #: joint viscous friction, N m / (rad/s)
    tau_max_Nm: float  #: joint torque limit
    drag_coefficient: float = 1.1  #: cross-flow C_D of a circular cylinder, subcritical Re
    axial_drag_coefficient: float = 0.01  #: skin-friction coefficient along the axis
    added_mass_coefficient: float = 1.0  #: C_a of a transverse circular cylinder (potential flow)
    volume_m3: float | None = None  #: displaced volume; None = the cylinder's own volume


@dataclass(frozen=True)
class ArmParams:
    """The manipulator: links and where it is mounted on the vehicle."""

    links: tuple[LinkParams, ...]
    r_body_arm0_m: np.ndarray  #: DH frame 0 origin in {B}
    R_body_arm0: np.ndarray  #: DH frame 0 axes in {B}
    R_link_tool: np.ndarray  #: tool frame {E} axes in the last DH frame
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray

    def __post_init__(self):
        n = len(self.links)
        for name, shape in (("r_body_arm0_m", (3,)), ("R_body_arm0", (3, 3)),
                            ("R_link_tool", (3, 3)), ("q_min_rad", (n,)), ("q_max_rad", (n,))):
            object.__setattr__(self, name, _ro(getattr(self, name), shape))

    @property
    def n_joints(self) -> int:
        return len(self.links)


@dataclass(frozen=True)
class ContactParams:
    """Compliant planar panel (paper eq. 2-4): f = k chi^n (1 + c chi_dot) for chi > 0.

    The panel is the plane x = panel_x_m with its normal along world +x. Unilateral: the panel
    never pulls (a Hunt-Crossley term that would pull on a fast withdrawal is clamped to zero).
    """

    stiffness: float = 300.0  #: k, N / m^n (paper: 300 N/m^2, quadratic)
    exponent: float = 2.0  #: n: 2 quadratic (paper), 1.5 Hertz, 1 linear
    damping: float = 0.0  #: Hunt-Crossley factor c, s/m
    friction: float = 0.1  #: Coulomb coefficient along the panel
    panel_x_m: float = 0.0
    friction_smoothing_mps: float = 1e-3  #: tangential speed over which Coulomb friction ramps


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant needs."""

    name: str
    vehicle: VehicleParams
    arm: ArmParams
    thrusters: ThrusterLayout
    contact: ContactParams = field(default_factory=ContactParams)
    env: EnvironmentParams = field(default_factory=EnvironmentParams)
    nominal_joints_rad: tuple[float, ...] = (0.0, 0.5, -0.5, 0.0)
