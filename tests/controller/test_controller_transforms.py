"""Error transformations, and the tests that settle the errata of docs/method.md sections 3.1 (eq. 16) and 3.2 (eq. 9c)."""

import numpy as np
import pytest

from uvms.controller.transforms import (
    L_matrix,
    R_corrected,
    R_printed,
    R_zeta,
    epsilon,
    epsilon_zeta,
    in_domain,
    orientation_error,
    orientation_error_rate,
    relative_cos,
    rotation_vector,
    xi_of_epsilon,
)

from _ctrl_helpers import expm_so3, random_rotation

CHANNELS = [(3.9, 1.0), (0.2, 0.2), (0.3, 0.3), (1.0, 2.5)]


def _grid(Ml, Mu, n=201):
    return np.linspace(-Ml, Mu, n + 2)[1:-1] * 0.995


@pytest.mark.parametrize("Ml,Mu", CHANNELS)
def test_R_corrected_is_the_derivative_of_eq13(Ml, Mu):
    xi = _grid(Ml, Mu)
    h = 1e-6 * min(Ml, Mu)
    fd = (epsilon(xi + h, Ml, Mu) - epsilon(xi - h, Ml, Mu)) / (2 * h)
    np.testing.assert_allclose(R_corrected(xi, Ml, Mu), fd, rtol=1e-6)
    assert np.all(R_corrected(xi, Ml, Mu) > 0)


@pytest.mark.parametrize("Ml,Mu", [(3.9, 1.0), (1.0, 2.5)])
def test_R_printed_is_not_the_derivative_when_M_is_asymmetric(Ml, Mu):
    xi = _grid(Ml, Mu)
    h = 1e-6 * min(Ml, Mu)
    fd = (epsilon(xi + h, Ml, Mu) - epsilon(xi - h, Ml, Mu)) / (2 * h)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(R_printed(xi, Ml, Mu) - fd) / fd
    # it matches only at xi = 0 (both equal 1/M_l + 1/M_u there)
    assert np.mean(rel > 1e-3) > 0.95
    assert np.isclose(R_printed(0.0, Ml, Mu), R_corrected(0.0, Ml, Mu))


@pytest.mark.parametrize("M", [0.2, 0.3])
def test_R_printed_equals_corrected_for_symmetric_channels(M):
    xi = _grid(M, M)
    np.testing.assert_allclose(R_printed(xi, M, M), R_corrected(xi, M, M), rtol=1e-14)


def test_force_channel_at_its_start_value_printed_R_has_the_wrong_sign():
    Ml, Mu = 3.9, 1.0  # paper: f* = 0.1 N below f_d = 4 N, f* = 5 N above
    xi0 = (0.5 - 4.0) / 1.0  # e_f(0) / rho_f(0), rho_f(0) = 1
    assert xi0 == -3.5 and in_domain(xi0, Ml, Mu)
    r_p, r_c = R_printed(xi0, Ml, Mu), R_corrected(xi0, Ml, Mu)
    np.testing.assert_allclose(r_p, (1 / 3.9 + 1) / ((1 + 3.5 / 3.9) * (1 - 3.5)))
    assert r_p < 0 < r_c
    np.testing.assert_allclose([r_p, r_c], [-0.26486, 2.72222], atol=1e-5)
    # the printed form is negative on the whole -3.9 < xi < -1 and singular at xi = -1 (= -M_upper),
    # inside the admissible set
    xi = np.linspace(-3.89, -1.01, 50)
    assert np.all(R_printed(xi, Ml, Mu) < 0)
    with np.errstate(divide="ignore"):
        assert not np.isfinite(R_printed(-1.0, Ml, Mu))


def test_epsilon_domain_and_inverse():
    Ml, Mu = 3.9, 1.0
    assert epsilon(0.0, Ml, Mu) == 0.0
    assert np.isnan(epsilon(-3.9, Ml, Mu)) and np.isnan(epsilon(1.0, Ml, Mu)) and np.isnan(epsilon(5.0, Ml, Mu))
    xi = _grid(Ml, Mu)
    np.testing.assert_allclose(xi_of_epsilon(epsilon(xi, Ml, Mu), Ml, Mu), xi, atol=1e-12)
    assert np.all(np.diff(epsilon(xi, Ml, Mu)) > 0)


def test_second_level_R_zeta_is_the_derivative_of_eq22():
    xi = np.linspace(-0.99, 0.99, 101)
    h = 1e-7
    fd = (epsilon_zeta(xi + h) - epsilon_zeta(xi - h)) / (2 * h)
    np.testing.assert_allclose(R_zeta(xi), fd, rtol=1e-6)
    assert np.isnan(epsilon_zeta(1.0)) and np.isnan(epsilon_zeta(-1.2))


# ---- orientation error (8c), L (10), and the rate (9c) -----------------------------------------


def test_orientation_error_sign_convention():
    rng = np.random.default_rng(2)
    R_d = random_rotation(rng)
    phi = np.array([0.01, -0.02, 0.015])
    R_e = expm_so3(phi) @ R_d  # actual = desired rotated by phi (world axes)
    np.testing.assert_allclose(orientation_error(R_e, R_d), -phi, atol=1e-5)
    np.testing.assert_allclose(orientation_error(R_d, R_d), 0, atol=1e-15)
    np.testing.assert_allclose(L_matrix(R_d, R_d), -np.eye(3), atol=1e-15)
    # the closed form equals eq. (10) as printed
    S = lambda d: np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
    R_e = random_rotation(rng)
    L10 = 0.5 * sum(S(R_e[:, c]) @ S(R_d[:, c]) for c in range(3))
    np.testing.assert_allclose(L_matrix(R_e, R_d), L10, atol=1e-14)
    e8c = 0.5 * sum(np.cross(R_e[:, c], R_d[:, c]) for c in range(3))
    np.testing.assert_allclose(orientation_error(R_e, R_d), e8c, atol=1e-14)


def test_L_is_singular_at_ninety_degrees():
    R_d = np.eye(3)
    R_e = expm_so3([0, 0, np.pi / 2])
    assert abs(np.linalg.det(L_matrix(R_e, R_d))) < 1e-12
    assert abs(np.linalg.det(L_matrix(expm_so3([0, 0, 1.2]), R_d))) > 1e-3


def _fd_rate(R_e0, R_d0, w_e, w_d, h=1e-6):
    def e(t):
        return orientation_error(expm_so3(w_e * t) @ R_e0, expm_so3(w_d * t) @ R_d0)

    return (e(h) - e(-h)) / (2 * h)


@pytest.mark.parametrize("seed", range(6))
def test_orientation_error_rate_is_LT_omega_e_minus_L_omega_d(seed):
    rng = np.random.default_rng(seed)
    R_e0, R_d0 = random_rotation(rng, 1.2), random_rotation(rng, 1.2)
    w_e, w_d = rng.normal(size=3), rng.normal(size=3)
    fd = _fd_rate(R_e0, R_d0, w_e, w_d)
    L = L_matrix(R_e0, R_d0)
    np.testing.assert_allclose(orientation_error_rate(R_e0, R_d0, w_e, w_d), fd, atol=1e-8)
    np.testing.assert_allclose(L.T @ w_e - L @ w_d, fd, atol=1e-8)
    # the paper's (9c), L (w_e - w_d), is wrong away from zero error ...
    assert np.linalg.norm(L @ (w_e - w_d) - fd) > 1e-2 * np.linalg.norm(fd)
    # ... and so is L^T (w_e - w_d) once the desired frame rotates too
    assert np.linalg.norm(L.T @ (w_e - w_d) - fd) > 1e-2 * np.linalg.norm(fd)


def test_with_a_fixed_desired_frame_the_rate_is_LT_omega_e_not_L_omega_e():
    rng = np.random.default_rng(11)
    R_e0, R_d0 = random_rotation(rng, 1.0), random_rotation(rng, 1.0)
    w_e = rng.normal(size=3)
    fd = _fd_rate(R_e0, R_d0, w_e, np.zeros(3))
    L = L_matrix(R_e0, R_d0)
    np.testing.assert_allclose(L.T @ w_e, fd, atol=1e-8)
    assert np.linalg.norm(L @ w_e - fd) > 1e-2 * np.linalg.norm(fd)
    # near zero error the two agree (L -> -I is symmetric)
    R_e1 = expm_so3([1e-4, -2e-4, 1e-4]) @ R_d0
    fd1 = _fd_rate(R_e1, R_d0, w_e, np.zeros(3))
    np.testing.assert_allclose(L_matrix(R_e1, R_d0) @ w_e, fd1, atol=1e-3)


def test_rotation_vector_is_the_log_at_every_angle_and_relative_cos_tells_half_round_from_none():
    """rotation_vector inverts exp(S(phi)) for |phi| up to pi (axes random, angles up to and at
    180 deg); e_o is blind at 180 deg (it vanishes as at 0) and relative_cos is not."""
    rng = np.random.default_rng(5)
    for th in (0.0, 1e-12, 1e-6, 0.3, 1.5, 2.5, np.pi - 1e-5, np.pi - 1e-8, np.pi):
        for _ in range(20):
            a = rng.normal(size=3)
            a /= np.linalg.norm(a)
            R = expm_so3(th * a)
            phi = rotation_vector(R)
            np.testing.assert_allclose(expm_so3(phi), R, atol=1e-9)
            assert np.linalg.norm(phi) == pytest.approx(th, abs=1e-7)
            if th < np.pi - 1e-4:
                np.testing.assert_allclose(phi, th * a, atol=1e-7)
    R_d = random_rotation(rng)
    half = expm_so3([np.pi, 0.0, 0.0]) @ R_d
    assert np.linalg.norm(orientation_error(half, R_d)) < 1e-12  # blind: as if aligned
    assert relative_cos(half, R_d) == pytest.approx(-1.0)
    assert relative_cos(R_d, R_d) == pytest.approx(1.0)
    assert relative_cos(expm_so3([0.0, np.pi / 2, 0.0]) @ R_d, R_d) == pytest.approx(0.0, abs=1e-12)
