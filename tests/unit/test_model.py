import numpy as np

from offboard.control.model import UnifiedModel, euler_rate_matrix_and_derivative

RNG = np.random.default_rng(7)
J = np.array([0.0217, 0.0217, 0.040])


def euler_dynamics_eta_ddot(eta, eta_dot, tau):
    """Ground truth: Euler's equations in the body frame, mapped to Euler-angle accelerations."""
    w, wd = euler_rate_matrix_and_derivative(eta[0], eta[1], eta_dot[0], eta_dot[1])
    omega = w @ eta_dot
    jm = np.diag(J)
    omega_dot = np.linalg.solve(jm, tau - np.cross(omega, jm @ omega))
    return np.linalg.solve(w, omega_dot - wd @ eta_dot)


def test_rotational_block_reproduces_euler_equations():
    model = UnifiedModel(2.064, J)
    for _ in range(20):
        eta = RNG.uniform(-0.6, 0.6, 3)
        eta_dot = RNG.uniform(-2, 2, 3)
        tau = RNG.uniform(-0.5, 0.5, 3)
        eta_ddot = euler_dynamics_eta_ddot(eta, eta_dot, tau)
        q = np.concatenate((np.zeros(3), eta))
        q_dot = np.concatenate((np.zeros(3), eta_dot))
        lhs = model.mass_matrix(q)[3:, 3:] @ eta_ddot + model.coriolis_matrix(q, q_dot)[3:, 3:] @ eta_dot
        w, _ = euler_rate_matrix_and_derivative(eta[0], eta[1], 0, 0)
        assert np.allclose(lhs, w.T @ tau, atol=1e-10)


def test_translational_block_and_gravity():
    model = UnifiedModel(2.0, J)
    q = np.zeros(6)
    # hovering: thrust m g up (-z NED) balances gravity: d = M q'' + C q' + G - u = 0
    u = np.array([0, 0, -2.0 * 9.80665, 0, 0, 0])
    assert np.allclose(model.lumped_disturbance(q, np.zeros(6), np.zeros(6), u), 0.0)
    # a 1 N push north with no input appears as +1 N of disturbance on x
    d = model.lumped_disturbance(q, np.zeros(6), np.array([0.5, 0, 9.80665, 0, 0, 0]), np.zeros(6))
    assert np.allclose(d, [1.0, 0, 0, 0, 0, 0])


def test_mass_matrix_positive_definite_and_m_dot_consistent():
    model = UnifiedModel(1.5, J)
    eta, eta_dot = np.array([0.4, -0.3, 1.0]), np.array([0.5, -0.2, 0.7])
    q = np.concatenate((np.zeros(3), eta))
    assert np.all(np.linalg.eigvalsh(model.mass_matrix(q)) > 0)
    h = 1e-7
    m0 = model.mass_matrix(q)[3:, 3:]
    m1 = model.mass_matrix(q + h * np.concatenate((np.zeros(3), eta_dot)))[3:, 3:]
    _, _, m_dot_qd, _ = model.rotational_terms(eta, eta_dot)
    assert np.allclose((m1 - m0) / h @ eta_dot, m_dot_qd, atol=1e-5)
