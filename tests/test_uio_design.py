"""UIO synthesis: the paper's equations, the existence checks, the K1 methods, blindness.

Independent references: the decoupling properties (H C E1 = E1, a residual unchanged by a
large unknown input on a simulated run by scipy.signal.dlsim), numpy pinv/matrix_rank,
python-control (obsv, dlqr), a direct full-order simulation of eq. 11/13 against the
realised residual generator.
"""

import inspect

import control
import numpy as np
import pytest
from scipy.signal import dlsim

from sil_common.model import load_model
from sil_common.parameters import load_parameters
from uio_bank.analysis import h2_norm, pbh_detectability, rank_condition
from uio_bank.bank import DesignSettings
from uio_bank.design import UIODesignError, augment_sensor_fault, design_uio


@pytest.fixture(scope='module')
def params():
    return load_parameters()


@pytest.fixture(scope='module')
def model(params):
    return load_model(params)[1]


@pytest.fixture(scope='module')
def knobs(params, model):
    """The K1 method and weights of the parameter file (design_uio has no defaults)."""
    return dict(DesignSettings.from_parameters(params).k1_options,
                sample_time=model.sample_time)


def observer_cases(model):
    """(name, A, B, C, E1) of the paper's unknown inputs and the robust ones."""
    A, B, B_d, C, Ts = model.A, model.B, model.B_d, model.C, model.sample_time
    m, p = B.shape[1], C.shape[0]
    cases = [(f'actuator {i + 1}', A, B, C, B[:, [i]]) for i in range(m)]
    cases.append(('ground', A, B, C, B_d))
    cases += [(f'actuator {i + 1} + ground', A, B, C, np.hstack([B[:, [i]], B_d]))
              for i in range(m)]
    for j in range(p):
        A_a, B_a, C_a, E_zeta, lift = augment_sensor_fault(A, B, C, j, Ts)
        cases.append((f'sensor {j + 1}', A_a, B_a, C_a, E_zeta))
        cases.append((f'sensor {j + 1} + ground', A_a, B_a, C_a,
                      np.hstack([lift @ B_d, E_zeta])))
    cases.append(('all actuators', A, B, C, B))
    return cases


def test_decoupling_properties(model, knobs):
    """H C E1 = E1 (so T E1 = 0: f1 never reaches the error), the eq. 14 definitions of T,
    F and K hold for the stored matrices, and everything that runs is stable."""
    for name, A, B, C, E1 in observer_cases(model):
        d = design_uio(A, B, C, E1, **knobs)
        n = A.shape[0]
        size = np.linalg.norm(d.H, 2) * np.linalg.norm(C, 2) * np.linalg.norm(E1, 2)
        assert np.abs(d.H @ C @ E1 - E1).max() <= 1e-12 * size, name
        assert np.abs(d.T @ E1).max() <= 1e-12 * size, name
        assert np.array_equal(d.T, np.eye(n) - d.H @ C), name
        assert np.array_equal(d.F, d.T @ A - d.K1 @ C), name
        assert np.array_equal(d.K, d.K1 + d.F @ d.H), name
        # F is stable on the observable part of (C, F); what is left are the unobservable
        # modes on the unit circle the design tolerates (z = 1 of velocity outputs): no
        # pole of F on or outside the unit circle is visible in C (PBH rank drop)
        V = d.observable_basis
        assert np.max(np.abs(np.linalg.eigvals(V.T @ d.F @ V)), initial=0) < 1, name
        for z in np.linalg.eigvals(d.F):
            if abs(z) >= 1 - 1e-6:
                pbh = np.vstack([z * np.eye(n) - d.F, C]) / max(np.linalg.norm(d.F, 2), 1)
                assert np.linalg.svd(pbh, compute_uv=False)[-1] < 1e-7, (name, z)
        assert np.all(np.abs(d.generator.poles) < 1), name


def simulate_residual(generator, measurement, command):
    """The residual of a generator over a record, by scipy (not the package's runtime)."""
    w = np.hstack([measurement, command])
    if generator.order == 0:
        return w @ generator.D.T
    return dlsim((generator.A, generator.B, generator.C, generator.D, 1.0), w)[1]


def outputs(A, E, C, signal):
    """y of x(k+1) = A x + E f(k), y = C x from x(0) = 0."""
    return dlsim((A, E, C, np.zeros((C.shape[0], E.shape[1])), 1.0), signal)[1]


def test_residual_ignores_a_large_unknown_input_on_a_simulated_run(model, knobs):
    """A random signal through E1, 10-100x larger in y than everything else, changes the
    residual by < 1e-9 of its own effect on y; a random other direction E2 does reach it."""
    n_samples = 3000
    for name, A, B, C, E1 in observer_cases(model):
        d = design_uio(A, B, C, E1, **knobs)
        rng = np.random.default_rng(11)
        u = 2e4 * rng.standard_normal((n_samples, B.shape[1]))
        E2 = 1e-4 * rng.standard_normal((A.shape[0], 1))
        y = outputs(A, np.hstack([B, E2]), C,
                    np.hstack([u, rng.standard_normal((n_samples, 1))]))
        unknown = rng.standard_normal((n_samples, E1.shape[1])) / np.linalg.norm(E1, axis=0)
        y_unknown = outputs(A, E1, C, 10.0 * unknown)
        assert np.abs(y_unknown).max() > 10 * np.abs(y).max(), name
        residual = simulate_residual(d.generator, y, u)
        with_unknown = simulate_residual(d.generator, y + y_unknown, u)
        change = np.abs(with_unknown - residual).max()
        assert change <= 1e-9 * np.abs(y_unknown).max(), (name, change)
        if name != 'all actuators':   # the blind one (test_all_actuator_observer_is_blind)
            assert np.abs(residual).max() > 1e-3 * np.abs(y).max(), name


def test_detectability_agrees_with_python_control(model, knobs):
    for name, A, B, C, E1 in observer_cases(model):
        d = design_uio(A, B, C, E1, **knobs)
        TA = d.T @ A
        rank_obsv = np.linalg.matrix_rank(control.obsv(TA, C), tol=1e-9)
        assert d.detectability.observable_dimension == rank_obsv, name
        # every unobservable mode is an eigenvalue where the PBH matrix loses rank
        for z in d.detectability.unobservable_modes:
            pbh = np.vstack([z * np.eye(A.shape[0]) - TA, C])
            assert np.linalg.svd(pbh, compute_uv=False)[-1] < 1e-7, name


def test_velocity_outputs_leave_unobservable_mode_at_one(model, knobs):
    """The measured fact of the issue: constant unknown force <-> z = 1 of (C, T A)."""
    d = design_uio(model.A, model.B, model.C, model.B[:, [1]], **knobs)
    modes = d.detectability.unobservable_modes
    assert modes.size == 1 and abs(modes[0] - 1) < 1e-9
    assert not d.detectability.detectable
    assert d.notes and 'unit circle' in d.notes[0]
    # ...and the generator that runs has every pole strictly inside
    assert np.max(np.abs(d.generator.poles)) < 1


def test_riccati_k1_matches_python_control_dlqr(model):
    A, B, C = model.A, model.B, model.C
    d = design_uio(A, B, C, B[:, [0]], k1_method='riccati', process_weight=2.0,
                   noise_weight=30.0)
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


def test_generator_equals_full_order_uio(model, knobs):
    """Eq. 11 and 13 simulated as written (full order z) give the realised residual."""
    A, B, C = model.A, model.B, model.C
    rng = np.random.default_rng(4)
    n_samples = 3000
    y = rng.normal(size=(n_samples, 3)) * 1e-2
    u = rng.normal(size=(n_samples, 3)) * 1e4
    for E1 in (B[:, [0]], model.B_d, np.hstack([B[:, [1]], model.B_d])):
        d = design_uio(A, B, C, E1, **knobs)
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


def test_ground_motion_is_a_combination_of_damper_forces(model, knobs):
    """B_d = B L_u^-1 M 1 exactly: so [B, B_d] has rank 3 and the robust #8 is blind too."""
    building = load_model(load_parameters())[0]
    forces = np.linalg.solve(building.damper_location, building.mass @ np.ones(3))
    assert np.allclose(model.B @ forces, model.B_d.ravel(), rtol=1e-9, atol=1e-15)
    assert rank_condition(model.C, np.hstack([model.B, model.B_d])).rank_E1 == 3
    d = design_uio(model.A, model.B, model.C, np.hstack([model.B, model.B_d]), **knobs)
    y_part, u_part = d.generator.split(3)
    assert h2_norm(y_part) < 1e-9 and h2_norm(u_part) * 1e6 < 1e-9   # u up to 1e6 N


def test_all_actuator_observer_is_blind(model, knobs):
    """rank(C B) = 3 = p: C H = I, C T = 0, so r = -C z obeys r+ = -C K1 r: no input."""
    d = design_uio(model.A, model.B, model.C, model.B, **knobs)
    assert np.linalg.matrix_rank(model.C @ model.B) == 3
    assert np.abs(model.C @ d.T).max() < 1e-9
    assert d.generator.order == 0 and np.abs(d.generator.D).max() < 1e-9


def test_rank_condition_rejects_too_many_unknown_inputs(model, knobs):
    # the dampers and a force on the first drift: 4 independent unknown inputs, 3 outputs
    E1 = np.hstack([model.B, np.eye(6)[:, [0]]])
    unit = E1 / np.linalg.norm(E1, axis=0)   # ranks do not depend on the inputs' units
    assert np.linalg.matrix_rank(model.C @ unit) == 3 < np.linalg.matrix_rank(unit) == 4
    assert not rank_condition(model.C, E1).holds
    with pytest.raises(UIODesignError, match=r'rank condition fails: rank\(C E1\) = 3 != '
                                             r'rank\(E1\) = 4 \(singular values'):
        design_uio(model.A, model.B, model.C, E1, **knobs)


def test_detectability_rejects_unstable_unobservable_mode(knobs):
    A = np.array([[1.5, 0.0], [0.0, 0.5]])   # mode 1.5 invisible in y
    C = np.array([[0.0, 1.0]])
    B = np.ones((2, 1))
    pbh = np.vstack([1.5 * np.eye(2) - A, C])
    assert np.linalg.matrix_rank(pbh) < 2
    assert not pbh_detectability(A, C).detectable
    with pytest.raises(UIODesignError, match=r'not detectable: unobservable mode.*1\.5'):
        design_uio(A, B, C, np.zeros((2, 0)), **knobs)


@pytest.mark.parametrize('kwargs, message', [
    ({'k1_method': 'trial_and_error'}, 'k1_method'),
    ({'noise_weight': 0.0}, 'weights must be positive'),
    ({'noise_weight': None}, 'weights must be positive'),
    ({'process_weight': float('nan')}, 'weights must be positive'),
    ({'k1_method': 'place', 'sample_time': None}, 'place needs'),
    ({'k1_method': 'place', 'bandwidth_rad_s': None}, 'place needs'),
])
def test_bad_options_are_one_line_errors(model, knobs, kwargs, message):
    with pytest.raises(UIODesignError, match=message) as error:
        design_uio(model.A, model.B, model.C, model.B[:, [0]], **dict(knobs, **kwargs))
    assert '\n' not in str(error.value)


def test_design_values_have_one_source(params):
    """The K1 method and weights come from the parameter file only: design_uio has no
    default for them, and every DesignSettings field is read from a uio.* key."""
    signature = inspect.signature(design_uio)
    assert signature.parameters['k1_method'].default is inspect.Parameter.empty
    for knob in ('process_weight', 'noise_weight', 'bandwidth_rad_s', 'sample_time'):
        assert signature.parameters[knob].default is None, knob
    with pytest.raises(TypeError, match='k1_method'):
        design_uio(np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 0)))
    fields = inspect.signature(DesignSettings).parameters
    assert all(f.default is inspect.Parameter.empty for f in fields.values())
    settings = DesignSettings.from_parameters(params)
    file_values = {'kind': 'uio.bank', 'k1_method': 'uio.k1_method',
                   'process_weight': 'uio.k1_process_weight',
                   'noise_weight': 'uio.k1_noise_weight',
                   'bandwidth_rad_s': 'uio.k1_bandwidth_rad_s',
                   'structure_threshold': 'uio.structure_threshold',
                   'band_hz': 'uio.band_hz',
                   'measurement_noise_std_m_s': 'uio.measurement_noise_std_m_s'}
    assert set(file_values) == set(fields)
    for field, key in file_values.items():
        value = getattr(settings, field)
        assert (list(value) if field == 'band_hz' else value) == params[key], field


def test_nan_model_is_rejected(model, knobs):
    A = model.A.copy()
    A[0, 0] = np.nan
    with pytest.raises(UIODesignError, match='NaN'):
        design_uio(A, model.B, model.C, model.B[:, [0]], **knobs)
