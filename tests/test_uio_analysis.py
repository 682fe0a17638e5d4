"""The hand-written analysis helpers of uio_bank against python-control and closed forms.

Seeded random stable discrete systems, some sampled fast like the building (poles within
1e-3 of z = 1), some not minimal. References: python-control ``frequency_response``,
``dcgain``, ``norm(sys, 2)``, ``series``, ``obsv``, ``dlyap``; the impulse response summed
for the H2 norm; for the balanced realisation (python-control's ``balred``/``gram`` need
slycot, absent here) its defining properties: equal diagonal Gramians, the Hankel values
sqrt(eig(Wc Wo)) of the original, the same transfer function, the minimal order, and the
balanced-truncation bound ||G - G_r||_inf <= 2 sum(dropped Hankel values).
"""

import control
import numpy as np
import pytest
from scipy.linalg import expm

from sil_common.model import load_model
from sil_common.parameters import load_parameters
from uio_bank.analysis import (
    RANK_TOL,
    balanced_realisation,
    band_peak_gain,
    dc_gain,
    frequency_response,
    gramian_factor,
    h2_norm,
    numerical_rank,
    observable_basis,
    observable_realisation,
    pbh_detectability,
    rank_condition,
    series,
    slowest_time_constant,
    structure_matrix,
)
from uio_bank.bank import bank_from_parameters

SEEDS = range(12)
SAMPLE_TIME = 1e-3


def random_stable(rng, n, p, m, fast=False):
    """(A, B, C, D) with every pole strictly inside the unit circle.

    ``fast``: a continuous system (poles at -0.5..-60 rad/s, some complex) sampled at 1 ms
    by the matrix exponential, so A = I + O(1e-3) as in the building; else a random A
    scaled to spectral radius 0.3..0.95.
    """
    if fast:
        blocks = []
        while sum(b.shape[0] for b in blocks) < n:
            sigma = -rng.uniform(0.5, 60.0)
            if n - sum(b.shape[0] for b in blocks) >= 2 and rng.random() < 0.6:
                omega = rng.uniform(1.0, 80.0)
                blocks.append(np.array([[sigma, omega], [-omega, sigma]]))
            else:
                blocks.append(np.array([[sigma]]))
        A_c = np.zeros((n, n))
        i = 0
        for b in blocks:
            A_c[i:i + b.shape[0], i:i + b.shape[0]] = b
            i += b.shape[0]
        Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
        A = expm(Q @ A_c @ Q.T * SAMPLE_TIME)
    else:
        A = rng.standard_normal((n, n))
        A *= rng.uniform(0.3, 0.95) / np.max(np.abs(np.linalg.eigvals(A)))
    return (A, rng.standard_normal((n, m)), rng.standard_normal((p, n)),
            rng.standard_normal((p, m)))


def random_case(seed):
    rng = np.random.default_rng(seed)
    n, p, m = int(rng.integers(1, 9)), int(rng.integers(1, 5)), int(rng.integers(1, 5))
    return rng, random_stable(rng, n, p, m, fast=seed % 2 == 1)


def as_control(system):
    return control.ss(*system, SAMPLE_TIME)


def control_response(system, frequencies_hz):
    """python-control's G(e^{j w Ts}) as (n_f, p, m)."""
    response = control.frequency_response(as_control(system), 2 * np.pi * frequencies_hz,
                                          squeeze=False)
    return np.moveaxis(np.asarray(response.complex), -1, 0)


FREQUENCIES_HZ = np.geomspace(0.01, 499.0, 61)   # ascending: python-control sorts them


@pytest.mark.parametrize('seed', SEEDS)
def test_frequency_response_is_the_per_frequency_solve_bit_for_bit(seed):
    """The stacked solve gives exactly the bytes of one solve per frequency (the loop it
    replaced): the bank's design, and so every golden stream, cannot move."""
    _, (A, B, C, D) = random_case(seed)
    z_values = np.exp(2j * np.pi * FREQUENCIES_HZ * SAMPLE_TIME)
    loop = np.array([D + C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B)
                     for z in z_values])
    assert np.array_equal(frequency_response((A, B, C, D), FREQUENCIES_HZ, SAMPLE_TIME), loop)
    p, m = D.shape
    static = frequency_response((np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0)), D),
                                FREQUENCIES_HZ, SAMPLE_TIME)     # order 0: G = D everywhere
    assert static.dtype == complex and np.array_equal(static, np.broadcast_to(D, static.shape))


@pytest.mark.parametrize('seed', SEEDS)
def test_frequency_response_equals_python_control(seed):
    _, system = random_case(seed)
    ours = frequency_response(system, FREQUENCIES_HZ, SAMPLE_TIME)
    reference = control_response(system, FREQUENCIES_HZ)
    assert ours.shape == reference.shape == (FREQUENCIES_HZ.size,) + system[3].shape
    scale = np.abs(reference).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(ours - reference) <= 1e-9 * scale)


@pytest.mark.parametrize('seed', SEEDS)
def test_dc_gain_equals_python_control(seed):
    _, system = random_case(seed)
    reference = control.dcgain(as_control(system)).reshape(system[3].shape)
    assert np.allclose(dc_gain(system), reference, rtol=1e-9,
                       atol=1e-9 * np.abs(reference).max())


@pytest.mark.parametrize('seed', SEEDS)
def test_band_peak_gain_equals_the_maximum_of_python_control_response(seed):
    _, system = random_case(seed)
    band = (0.2, 40.0)
    grid = np.geomspace(*band, 400)   # band_peak_gain's documented grid
    column_norms = np.linalg.norm(control_response(system, grid), axis=1)
    assert np.allclose(band_peak_gain(system, band, SAMPLE_TIME), column_norms.max(axis=0),
                       rtol=1e-9)


def impulse_energy(system, samples):
    """sum_k ||h_k||_F^2 with h_0 = D, h_k = C A^(k-1) B: the H2 norm squared, truncated."""
    A, B, C, D = system
    total, x = float(np.sum(D * D)), B.copy()
    for _ in range(samples):
        total += float(np.sum((C @ x) ** 2))
        x = A @ x
    return total


@pytest.mark.parametrize('seed', SEEDS)
def test_h2_norm_equals_python_control_and_the_impulse_response(seed):
    _, system = random_case(seed)
    reference = control.norm(as_control(system), 2)
    assert h2_norm(system) == pytest.approx(reference, rel=1e-9)
    if seed % 2 == 0:   # radius <= 0.95: 2000 samples leave < 0.95^4000 of the energy
        assert h2_norm(system) == pytest.approx(np.sqrt(impulse_energy(system, 2000)),
                                                rel=1e-9)


def test_h2_norm_of_a_static_map_and_a_first_order_lag():
    """Closed forms: ||D||_F; and h_k = c b a^(k-1): H2^2 = (c b)^2 / (1 - a^2)."""
    D = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert h2_norm((np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), D)) == \
        pytest.approx(np.sqrt(30.0), rel=1e-15)
    a, b, c = 0.9, 2.0, 0.5
    lag = (np.array([[a]]), np.array([[b]]), np.array([[c]]), np.zeros((1, 1)))
    assert h2_norm(lag) == pytest.approx(abs(c * b) / np.sqrt(1 - a * a), rel=1e-12)


@pytest.mark.parametrize('seed', SEEDS)
def test_series_equals_python_control(seed):
    rng, first = random_case(seed)
    p1 = first[2].shape[0]
    second = random_stable(rng, int(rng.integers(1, 5)), int(rng.integers(1, 4)), p1)
    ours = frequency_response(series(first, second), FREQUENCIES_HZ, SAMPLE_TIME)
    # control.series(a, b) is b * a: a first, then b
    reference = control.frequency_response(
        control.series(as_control(first), as_control(second)), 2 * np.pi * FREQUENCIES_HZ,
        squeeze=False)
    reference = np.moveaxis(np.asarray(reference.complex), -1, 0)
    scale = np.abs(reference).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(ours - reference) <= 1e-9 * scale)


@pytest.mark.parametrize('seed', SEEDS)
def test_gramian_factor_equals_the_lyapunov_solution(seed):
    _, (A, B, C, _) = random_case(seed)
    for matrix, drive in ((A, B), (A.T, C.T)):
        factor = gramian_factor(matrix, drive)
        reference = control.dlyap(matrix, drive @ drive.T)
        assert factor.shape[0] == A.shape[0] and factor.shape[1] <= A.shape[0] + drive.shape[1]
        assert np.allclose(factor @ factor.T, reference, rtol=0,
                           atol=1e-9 * np.abs(reference).max())


def non_minimal(rng, fast):
    """A random stable system with 3 minimal, 2 uncontrollable and 2 unobservable states,
    mixed by a random orthogonal similarity (hidden to rounding: a non-orthogonal one
    leaves them at eps cond(S), 1e-13, the routine's own threshold); returns it and its
    minimal part."""
    minimal = random_stable(rng, 3, 2, 2, fast)
    hidden_u = random_stable(rng, 2, 2, 2, fast)
    hidden_o = random_stable(rng, 2, 2, 2, fast)
    A = np.zeros((7, 7))
    A[:3, :3], A[3:5, 3:5], A[5:, 5:] = minimal[0], hidden_u[0], hidden_o[0]
    B = np.vstack([minimal[1], np.zeros((2, 2)), hidden_o[1]])
    C = np.hstack([minimal[2], hidden_u[2], np.zeros((2, 2))])
    Q = np.linalg.qr(rng.standard_normal((7, 7)))[0]
    return (Q @ A @ Q.T, Q @ B, C @ Q.T, minimal[3]), minimal


def krylov_rank(A, C):
    """rank of obsv((A - I) / ||A - I||, C), relative tolerance 1e-9: the observable
    subspace of (C, A) (shifting A does not change it) without the raw powers of A =
    I + O(1e-3), whose genuine directions numpy's default tolerance calls rounding."""
    shifted = A - np.eye(A.shape[0])
    s = np.linalg.svd(control.obsv(shifted / np.linalg.norm(shifted, 2), C),
                      compute_uv=False)
    return int(np.sum(s > 1e-9 * s[0]))


def independent_hankel_values(system, input_scale):
    A, B, C, _ = system
    B = B * input_scale
    Wc, Wo = control.dlyap(A, B @ B.T), control.dlyap(A.T, C.T @ C)
    return np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo))))[::-1]


@pytest.mark.parametrize('seed', SEEDS)
def test_balanced_realisation_is_balanced_and_keeps_the_transfer_function(seed):
    rng, system = random_case(seed)
    scale = rng.uniform(0.1, 10.0, system[1].shape[1])
    A_b, B_b, C_b, D_b, hankel = balanced_realisation(*system, scale)
    balanced = (A_b, B_b, C_b, D_b)
    k = A_b.shape[0]
    reference = independent_hankel_values(system, scale)
    # eig(Wc Wo) gives the squares to ~eps ||Wc|| ||Wo||: compare squares, not roots
    assert np.allclose(hankel ** 2, reference ** 2, rtol=1e-6, atol=1e-9 * reference[0] ** 2)
    assert k == int(np.sum(hankel > 1e-13 * max(hankel[0], 1.0)))
    # the Gramians of the result (inputs scaled) are both diag(hankel values)
    B_s = B_b * scale
    for gramian in (control.dlyap(A_b, B_s @ B_s.T), control.dlyap(A_b.T, C_b.T @ C_b)):
        assert np.allclose(gramian, np.diag(hankel[:k]), rtol=0, atol=1e-8 * hankel[0])
    ours = frequency_response(balanced, FREQUENCIES_HZ, SAMPLE_TIME)
    original = control_response(system, FREQUENCIES_HZ)
    assert np.all(np.abs(ours - original)
                  <= 1e-8 * np.abs(original).max(axis=(1, 2), keepdims=True))
    assert np.max(np.abs(np.linalg.eigvals(A_b))) < 1


@pytest.mark.parametrize('seed', SEEDS)
def test_balanced_realisation_removes_exactly_the_hidden_states(seed):
    rng = np.random.default_rng(100 + seed)
    system, minimal = non_minimal(rng, fast=seed % 2 == 1)
    assert krylov_rank(system[0].T, system[1].T) == 5 == krylov_rank(system[0], system[2])
    A_b, B_b, C_b, D_b, hankel = balanced_realisation(*system, np.ones(2))
    assert A_b.shape == (3, 3)
    assert np.all(hankel[3:] < 1e-10 * hankel[0])
    ours = frequency_response((A_b, B_b, C_b, D_b), FREQUENCIES_HZ, SAMPLE_TIME)
    reference = control_response(minimal, FREQUENCIES_HZ)
    assert np.all(np.abs(ours - reference)
                  <= 1e-7 * np.abs(reference).max(axis=(1, 2), keepdims=True))


@pytest.mark.parametrize('seed', SEEDS)
def test_balanced_truncation_obeys_the_twice_the_tail_bound(seed):
    """With a loose tolerance the routine truncates genuine states: the error (input-
    scaled, sampled on a fine grid) stays within 2 x the sum of the dropped values."""
    rng, system = random_case(seed)
    scale = rng.uniform(0.5, 2.0, system[1].shape[1])
    A_b, B_b, C_b, D_b, hankel = balanced_realisation(*system, scale, tol=0.05)
    dropped = hankel[A_b.shape[0]:]
    grid = np.linspace(0.0, 500.0, 4001)
    error = (frequency_response(system, grid, SAMPLE_TIME)
             - frequency_response((A_b, B_b, C_b, D_b), grid, SAMPLE_TIME)) * scale
    worst = np.max(np.linalg.norm(error, ord=2, axis=(1, 2)))
    rounding = 1e-9 * np.abs(frequency_response(system, grid, SAMPLE_TIME)).max()
    assert worst <= 2 * np.sum(dropped) + rounding
    if dropped.size:
        assert worst >= dropped[0] * 0.999   # and no better than the first dropped value


@pytest.mark.parametrize('seed', SEEDS)
def test_observable_realisation_is_minimal_in_outputs_and_keeps_the_map(seed):
    rng = np.random.default_rng(200 + seed)
    system, _ = non_minimal(rng, fast=seed % 2 == 1)
    A_o, B_o, C_o, D_o, basis = observable_realisation(*system)
    rank_obsv = krylov_rank(system[0], system[2])
    assert A_o.shape == (rank_obsv, rank_obsv) == (5, 5)
    assert np.allclose(basis.T @ basis, np.eye(5), atol=1e-12)
    assert krylov_rank(A_o, C_o) == 5
    ours = frequency_response((A_o, B_o, C_o, D_o), FREQUENCIES_HZ, SAMPLE_TIME)
    reference = control_response(system, FREQUENCIES_HZ)
    assert np.all(np.abs(ours - reference)
                  <= 1e-8 * np.abs(reference).max(axis=(1, 2), keepdims=True))


@pytest.mark.parametrize('seed', SEEDS)
def test_observable_basis_spans_the_row_space_of_python_control_obsv(seed):
    rng = np.random.default_rng(300 + seed)
    system, _ = non_minimal(rng, fast=seed % 2 == 1)
    A, C = system[0], system[2]
    basis = observable_basis(A, C)
    u, s, _ = np.linalg.svd(control.obsv(A, C).T)
    reference = u[:, :int(np.sum(s > 1e-9 * s[0]))]
    assert np.allclose(basis @ basis.T, reference @ reference.T, atol=1e-8)
    detectability = pbh_detectability(A, C)
    assert detectability.observable_dimension == 5
    # the unobservable modes are where the PBH matrix loses rank
    for z in detectability.unobservable_modes:
        pbh = np.vstack([z * np.eye(7) - A, C])
        assert np.linalg.svd(pbh, compute_uv=False)[-1] < 1e-8 * np.linalg.norm(A, 2)
    assert detectability.detectable


def test_numerical_rank_and_rank_condition_against_numpy():
    rng = np.random.default_rng(5)
    for rank in range(0, 5):
        matrix = rng.standard_normal((6, rank)) @ rng.standard_normal((rank, 4))
        found, singular_values = numerical_rank(matrix)
        tol = RANK_TOL * singular_values[0] if singular_values[0] > 0 else 0
        assert found == np.linalg.matrix_rank(matrix, tol=tol) == rank
    C = rng.standard_normal((3, 6))
    E1 = rng.standard_normal((6, 2)) * np.array([1e-6, 1e6])   # units must not matter
    assert rank_condition(C, E1).holds and rank_condition(C, E1).rank_E1 == 2
    too_many = rng.standard_normal((6, 4))
    condition = rank_condition(C, too_many)
    assert (condition.rank_E1, condition.rank_CE1) == (4, 3) and not condition.holds


def test_structure_matrix_and_time_constant_closed_forms():
    gains = np.array([[1.0, 1e-12, 0.0], [1e-3, 2.0, 0.0]])
    expected = np.array([[True, False, False], [True, True, False]])
    assert np.array_equal(structure_matrix(gains, 1e-6), expected)
    A = np.diag([0.5, np.exp(-SAMPLE_TIME / 0.25)])
    assert slowest_time_constant(A, SAMPLE_TIME) == pytest.approx(0.25, rel=1e-12)
    assert slowest_time_constant(np.zeros((0, 0)), SAMPLE_TIME) == 0.0
    assert slowest_time_constant(np.eye(2), SAMPLE_TIME) == float('inf')


@pytest.fixture(scope='module')
def shipped_bank():
    return bank_from_parameters(load_parameters())


def test_shipped_generators_are_balanced_and_equal_the_full_order_uio(shipped_bank):
    """On what runs: each generator's input-scaled Gramians are diag(hankel values), and
    its transfer function equals the full-order UIO of eq. 11/13 (python-control) over the
    analysis band (the observable-part projection and the truncation changed nothing)."""
    model = load_model(load_parameters())[1]
    band = np.geomspace(0.1, 20.0, 40)
    for observer in shipped_bank.observers:
        d, g = observer.design, observer.design.generator
        p = d.n_outputs
        full = (d.F, np.hstack([d.K, d.T @ d.B]), -d.C,
                np.hstack([np.eye(p) - d.C @ d.H, np.zeros((p, d.B.shape[1]))]))
        reference = control_response(full, band)
        ours = frequency_response(g.as_tuple, band, model.sample_time)
        # compare with inputs at their typical sizes (y 1 m/s, u_i 1/||B_i|| N, as the
        # design scales them): the u columns are ~1e-7 per N
        input_scale = np.concatenate([np.ones(p), 1 / np.linalg.norm(d.B, axis=0)])
        error = np.abs(ours - reference) * input_scale
        size = np.abs(reference * input_scale).max()
        # the full-order reference itself cancels like ||H||^2 (robust #5: ||H|| = 3.3e3,
        # measured 1e-7 relative; the others, ||H|| <= 1.4: <= 4e-13)
        conditioning = max(1.0, np.linalg.norm(d.H, 2)) ** 2
        assert error.max() <= 1e-12 * conditioning * size + 1e-15, observer.number
        if g.order == 0:
            continue
        B_s = g.B * input_scale
        hankel = d.hankel_values[:g.order]
        for gramian in (control.dlyap(g.A, B_s @ B_s.T), control.dlyap(g.A.T, g.C.T @ g.C)):
            assert np.allclose(gramian, np.diag(hankel), rtol=0, atol=1e-9 * hankel[0]), \
                observer.number
