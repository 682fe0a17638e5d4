"""UIO synthesis: the paper's equations, the existence checks, the K1 methods, blindness.

Independent references: numpy pinv/matrix_rank, python-control (obsv, dlqr), a direct
full-order simulation of eq. 11/13 against the realised residual generator.
"""

import control
import numpy as np
import pytest

from sil_common.model import load_model
from sil_common.parameters import load_parameters
from uio_bank.analysis import h2_norm, pbh_detectability, rank_condition
from uio_bank.design import UIODesignError, augment_sensor_fault, design_uio


@pytest.fixture(scope='module')
def model():
    return load_model(load_parameters())[1]


def observer_cases(model):
    """(name, A, B, C, E1) of the paper's unknown inputs and the robust ones."""
    A, B, B_d, C, Ts = model.A, model.B, model.B_d, model.C, model.sample_time
    cases = [(f'actuator {i + 1}', A, B, C, B[:, [i]]) for i in range(3)]
    cases.append(('ground', A, B, C, B_d))
    cases += [(f'actuator {i + 1} + ground', A, B, C, np.hstack([B[:, [i]], B_d]))
              for i in range(3)]
    for j in range(3):
        A_a, B_a, C_a, E_zeta, lift = augment_sensor_fault(A, B, C, j, Ts)
        cases.append((f'sensor {j + 1}', A_a, B_a, C_a, E_zeta))
        cases.append((f'sensor {j + 1} + ground', A_a, B_a, C_a,
                      np.hstack([lift @ B_d, E_zeta])))
    cases.append(('all actuators', A, B, C, B))
    return cases


def test_paper_equations_hold(model):
    for name, A, B, C, E1 in observer_cases(model):
        d = design_uio(A, B, C, E1)
        H = E1 @ np.linalg.pinv(C @ E1)
        scale = np.linalg.norm(H) + 1
        assert np.allclose(d.H, H, atol=1e-12 * scale), name
        assert np.abs(d.T @ E1).max() <= 1e-9 * scale * np.abs(E1).max(), name    # T E1 = 0
        assert np.allclose(d.T, np.eye(A.shape[0]) - H @ C, atol=1e-12 * scale), name
        assert np.allclose(d.F, d.T @ A - d.K1 @ C, atol=1e-12 * scale ** 2), name
        assert np.allclose(d.K, d.K1 + d.F @ d.H, atol=1e-12 * scale ** 3), name
        assert np.all(np.abs(d.generator.poles) < 1), name


def test_detectability_agrees_with_python_control(model):
    for name, A, B, C, E1 in observer_cases(model):
        d = design_uio(A, B, C, E1)
        TA = d.T @ A
        rank_obsv = np.linalg.matrix_rank(control.obsv(TA, C), tol=1e-9)
        assert d.detectability.observable_dimension == rank_obsv, name
        # every unobservable mode is an eigenvalue where the PBH matrix loses rank
        for z in d.detectability.unobservable_modes:
            pbh = np.vstack([z * np.eye(A.shape[0]) - TA, C])
            assert np.linalg.svd(pbh, compute_uv=False)[-1] < 1e-7, name


def test_velocity_outputs_leave_unobservable_mode_at_one(model):
    """The measured fact of the issue: constant unknown force <-> z = 1 of (C, T A)."""
    d = design_uio(model.A, model.B, model.C, model.B[:, [1]])
    modes = d.detectability.unobservable_modes
    assert modes.size == 1 and abs(modes[0] - 1) < 1e-9
    assert not d.detectability.detectable
    assert d.notes and 'unit circle' in d.notes[0]
    # ...and the generator that runs has every pole strictly inside
    assert np.max(np.abs(d.generator.poles)) < 1


def test_riccati_k1_matches_python_control_dlqr(model):
    A, B, C = model.A, model.B, model.C
    d = design_uio(A, B, C, B[:, [0]], process_weight=2.0, noise_weight=30.0)
    V = d.observable_basis
    A_o, C_o = V.T @ d.T @ A @ V, C @ V
    gain, _, _ = control.dlqr(A_o.T, C_o.T, 2.0 * np.eye(V.shape[1]), 30.0 * np.eye(3))
    assert np.allclose(d.K1, V @ gain.T, rtol=1e-8, atol=1e-12)


def test_place_puts_the_requested_poles(model):
    A, B, C, Ts = model.A, model.B, model.C, model.sample_time
    d = design_uio(A, B, C, B[:, [2]], k1_method='place', bandwidth_rad_s=80.0, sample_time=Ts)
    V = d.observable_basis
    placed = np.sort(np.linalg.eigvals(V.T @ d.F @ V).real)
    wanted = np.sort(np.exp(-80.0 * (1 + 0.1 * np.arange(V.shape[1])) * Ts))
    assert np.allclose(placed, wanted, rtol=1e-6)


def test_generator_equals_full_order_uio(model):
    """Eq. 11 and 13 simulated as written (full order z) give the realised residual."""
    A, B, C = model.A, model.B, model.C
    rng = np.random.default_rng(4)
    n_samples = 3000
    y = rng.normal(size=(n_samples, 3)) * 1e-2
    u = rng.normal(size=(n_samples, 3)) * 1e4
    for E1 in (B[:, [0]], model.B_d, np.hstack([B[:, [1]], model.B_d])):
        d = design_uio(A, B, C, E1)
        z = np.zeros(6)
        full = []
        for k in range(n_samples):
            full.append(y[k] - C @ (z + d.H @ y[k]))
            z = d.F @ z + d.T @ B @ u[k] + d.K @ y[k]
        g = d.generator
        xi = np.zeros(g.order)
        realised = []
        for k in range(n_samples):
            w = np.concatenate([y[k], u[k]])
            realised.append(g.C @ xi + g.D @ w)
            xi = g.A @ xi + g.B @ w
        full, realised = np.array(full), np.array(realised)
        assert np.max(np.abs(full - realised)) < 1e-9 * np.max(np.abs(full))


def test_ground_motion_is_a_combination_of_damper_forces(model):
    """B_d = B L_u^-1 M 1 exactly: so [B, B_d] has rank 3 and the robust #8 is blind too."""
    building = load_model(load_parameters())[0]
    forces = np.linalg.solve(building.damper_location, building.mass @ np.ones(3))
    assert np.allclose(model.B @ forces, model.B_d.ravel(), rtol=1e-9, atol=1e-15)
    assert rank_condition(model.C, np.hstack([model.B, model.B_d])).rank_E1 == 3
    d = design_uio(model.A, model.B, model.C, np.hstack([model.B, model.B_d]))
    y_part, u_part = d.generator.split(3)
    assert h2_norm(y_part) < 1e-9 and h2_norm(u_part) * 1e6 < 1e-9   # u up to 1e6 N


def test_all_actuator_observer_is_blind(model):
    """rank(C B) = 3 = p: C H = I, C T = 0, so r = -C z obeys r+ = -C K1 r: no input."""
    d = design_uio(model.A, model.B, model.C, model.B)
    assert np.linalg.matrix_rank(model.C @ model.B) == 3
    assert np.abs(model.C @ d.T).max() < 1e-9
    assert d.generator.order == 0 and np.abs(d.generator.D).max() < 1e-9


def test_rank_condition_rejects_too_many_unknown_inputs(model):
    # the dampers and a force on the first drift: 4 independent unknown inputs, 3 outputs
    E1 = np.hstack([model.B, np.eye(6)[:, [0]]])
    unit = E1 / np.linalg.norm(E1, axis=0)   # ranks do not depend on the inputs' units
    assert np.linalg.matrix_rank(model.C @ unit) == 3 < np.linalg.matrix_rank(unit) == 4
    assert not rank_condition(model.C, E1).holds
    with pytest.raises(UIODesignError, match=r'rank condition fails: rank\(C E1\) = 3 != '
                                             r'rank\(E1\) = 4 \(singular values'):
        design_uio(model.A, model.B, model.C, E1)


def test_detectability_rejects_unstable_unobservable_mode():
    A = np.array([[1.5, 0.0], [0.0, 0.5]])   # mode 1.5 invisible in y
    C = np.array([[0.0, 1.0]])
    B = np.ones((2, 1))
    pbh = np.vstack([1.5 * np.eye(2) - A, C])
    assert np.linalg.matrix_rank(pbh) < 2
    assert not pbh_detectability(A, C).detectable
    with pytest.raises(UIODesignError, match=r'not detectable: unobservable mode.*1\.5'):
        design_uio(A, B, C, np.zeros((2, 0)))


@pytest.mark.parametrize('kwargs, message', [
    ({'k1_method': 'trial_and_error'}, 'k1_method'),
    ({'noise_weight': 0.0}, 'weights must be positive'),
    ({'k1_method': 'place', 'sample_time': None}, 'place needs'),
])
def test_bad_options_are_one_line_errors(model, kwargs, message):
    with pytest.raises(UIODesignError, match=message):
        design_uio(model.A, model.B, model.C, model.B[:, [0]], **kwargs)


def test_nan_model_is_rejected(model):
    A = model.A.copy()
    A[0, 0] = np.nan
    with pytest.raises(UIODesignError, match='NaN'):
        design_uio(A, model.B, model.C, model.B[:, [0]])
