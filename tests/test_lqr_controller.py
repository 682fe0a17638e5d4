"""LQR gain against python-control, closed-loop stability, the estimator."""

import control
import numpy as np
import pytest

from lqr_controller.lqr import LqrController, LqrDesign, dlqr
from sil_common.model import load_model
from sil_common.parameters import ParameterError, load_parameters


@pytest.fixture(scope='module')
def setup():
    params = load_parameters()
    _, model = load_model(params)
    return params, model


def test_gain_matches_python_control(setup):
    params, model = setup
    Q, R = 1e3 * np.eye(6), 1e-3 * np.eye(3)
    K_ref, S_ref, E_ref = control.dlqr(model.A, model.B, Q, R)
    K, S, E = dlqr(model.A, model.B, Q, R)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8, atol=1e-12 * np.abs(K_ref).max())
    np.testing.assert_allclose(S, S_ref, rtol=1e-8)
    np.testing.assert_allclose(np.sort_complex(E), np.sort_complex(E_ref), rtol=1e-10)
    design = LqrDesign.from_parameters(params, model)
    np.testing.assert_allclose(design.K, K_ref, rtol=1e-8, atol=1e-12 * np.abs(K_ref).max())


def test_closed_loop_and_estimator_poles_inside_unit_circle(setup):
    params, model = setup
    design = LqrDesign.from_parameters(params, model)
    n = model.n_states
    # plant + current-estimate Kalman filter + LQR, in (x, estimation error) coordinates
    feedback = model.A - model.B @ design.K
    error = (np.eye(n) - design.L @ model.C) @ model.A
    closed = np.block([[feedback, model.B @ design.K @ (np.eye(n) - design.L @ model.C)],
                       [np.zeros((n, n)), error]])
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 1
    assert np.max(np.abs(np.linalg.eigvals(error))) < 1


def test_estimator_tracks_the_state_from_velocities_only(setup):
    """Drifts are not measured: the estimate of x_k from y_0..y_k must converge to x_k."""
    params, model = setup
    controller = LqrController.from_parameters(params, model)
    x = np.array([0.01, -0.005, 0.002, 0.0, 0.0, 0.0])   # unknown initial drift
    errors = []
    for _ in range(10_000):
        u = controller.step(model.C @ x)
        errors.append(np.linalg.norm(controller.state_estimate - x))
        x = model.A @ x + model.B @ u
    # slowest error mode |z| = 0.99927: e^-7 after 10 s
    assert errors[0] > 5e-3
    assert errors[-1] < 1e-2 * errors[0]


def test_force_limit_clips(setup):
    params, model = setup
    limited = dict(params, **{'controller.force_limit_N': 1.0})
    controller = LqrController.from_parameters(limited, model)
    u = controller.step(np.array([10.0, -10.0, 10.0]))
    assert np.all(np.abs(u) <= 1.0) and np.any(np.abs(u) == 1.0)
    with pytest.raises(ParameterError, match='force_limit_N'):
        LqrController.from_parameters(dict(params, **{'controller.force_limit_N': -1.0}), model)
