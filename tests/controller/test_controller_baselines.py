"""Baselines: signs, monitoring, input faults, bounded effort."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uvms.controller.baselines import BaselineParams, baseline_init, baseline_params_from_ppc, baseline_step
from uvms.controller.design import PAPER_STIFFNESS_BOUND_NPM
from uvms.controller.kinematics import jacobian, paper_arm_kinematics, rot_to_quat, tool_pose
from uvms.controller.ppc import ControllerInput, PPCParams
from uvms.controller.references import Reference

KIN = paper_arm_kinematics()
TAU_MAX = np.array([40.0, 40, 60, 5, 5, 5, 4, 6, 4, 2])
Q0 = np.array([0.0, 0.5, -0.5, 0.0])
P = PPCParams(kin=KIN, tau_max=TAU_MAX, k=0.002, K_zeta=0.05, rho_zeta_inf=0.5)


def inp(t=0.0, f=4.0, nu=np.zeros(6), q=Q0):
    return ControllerInput(t, np.zeros(3), rot_to_quat(np.eye(3)), np.asarray(nu, float), np.asarray(q, float),
                           np.zeros(4), f)


def ref(dy=0.0):
    p_t, R_t = tool_pose(KIN, np.zeros(3), np.eye(3), Q0)
    return Reference(0.0, 4.0, 0.0, p_t[1:] + [dy, 0.0], np.zeros(2), R_t, np.zeros(3))


@pytest.mark.parametrize("kind", ["pi", "impedance"])
def test_low_force_pushes_into_the_panel(kind):
    B = baseline_params_from_ppc(P, kind, PAPER_STIFFNESS_BOUND_NPM)
    s = baseline_init(B, inp(f=3.0), ref())
    for k in range(5):
        tau, tel, s = baseline_step(B, s, inp(t=k * 1e-3, f=3.0), ref())
    J = jacobian(KIN, np.eye(3), Q0)
    assert (J @ tel.zeta_r)[0] > 0 and tau[0] > 0
    assert tel.mode == "tracking" and not tel.breach


def test_pi_gains_match_the_ppc_linearisation():
    B = baseline_params_from_ppc(P, "pi", PAPER_STIFFNESS_BOUND_NPM)
    R0 = 1 / P.M_lower + 1 / P.M_upper
    rmin = P.rho_inf / np.maximum(P.M_lower, P.M_upper)
    np.testing.assert_allclose(B.kp, P.k * R0**2 / rmin**2)
    np.testing.assert_allclose(B.g, 4 * P.K_zeta / P.rho_zeta_inf**2)
    I = baseline_params_from_ppc(P, "impedance", PAPER_STIFFNESS_BOUND_NPM)
    np.testing.assert_allclose(1.0 / I.d_d[0], B.kp[0])  # admittance gain = P force gain


def test_envelopes_are_monitored_not_enforced():
    B = baseline_params_from_ppc(P, "pi", PAPER_STIFFNESS_BOUND_NPM)
    B = BaselineParams(**{**{k: getattr(B, k) for k in B.__dataclass_fields__ if not k.startswith("_")},
                          "force_filter_hz": 0.0})
    s = baseline_init(B, inp(), ref())
    tau, tel, s = baseline_step(B, s, inp(t=0.001, f=5.5), ref())  # xi_f = 1.5 >= M_upper
    assert tel.breach and tel.new_breach and tel.breach_channel == "f" and tel.mode == "tracking"
    assert np.any(tau != 0)
    tau, tel, s = baseline_step(B, s, inp(t=0.002, f=4.0), ref())
    assert tel.breach and not tel.new_breach


def test_non_finite_input_zero_effort_then_resume():
    B = baseline_params_from_ppc(P, "impedance", PAPER_STIFFNESS_BOUND_NPM)
    s = baseline_init(B, inp(), ref())
    tau, tel, s = baseline_step(B, s, inp(t=0.001, f=np.nan), ref())
    np.testing.assert_array_equal(tau, 0.0)
    assert tel.mode == "breach-safe" and tel.breach_channel == "input:f_meas_N"
    tau, tel, s = baseline_step(B, s, inp(t=0.002, f=3.0), ref())
    assert tel.mode == "tracking" and np.all(np.isfinite(tau))


def test_validation():
    with pytest.raises(ValueError, match="kind"):
        BaselineParams(kind="lqr", kin=KIN, tau_max=TAU_MAX, kp=1.0, g=1.0)
    with pytest.raises(ValueError, match="tau_max"):
        BaselineParams(kind="pi", kin=KIN, tau_max=np.ones(3), kp=1.0, g=1.0)


_any = st.one_of(st.floats(-1e6, 1e6), st.floats(allow_nan=True, allow_infinity=True))


@settings(max_examples=150, deadline=None)
@given(kind=st.sampled_from(["pi", "impedance"]), f=_any, nu=st.lists(_any, min_size=6, max_size=6),
       q=st.lists(st.floats(-4, 4), min_size=4, max_size=4), dy=st.floats(-3, 3))
def test_any_input_gives_finite_bounded_effort(kind, f, nu, q, dy):
    B = baseline_params_from_ppc(P, kind, PAPER_STIFFNESS_BOUND_NPM)
    s = baseline_init(B, inp(), ref())
    for x in (inp(t=0.001, f=f, nu=nu, q=q), inp(t=0.002)):
        tau, tel, s = baseline_step(B, s, x, ref(dy))
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= TAU_MAX)
