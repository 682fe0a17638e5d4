"""What a linear residual generator can see: rank, detectability, minimal part, gains.

Pure numpy/scipy (no rclpy). Discrete-time systems are ``(A, B, C, D)`` tuples of arrays,
``x(k+1) = A x + B w``, ``r = C x + D w``. The functions follow the textbook names
(FaultDetectionTools.jl ``FDIanalysis``/``FDIperformance``, python-control ``obsv``).

Hand-written so that the runtime needs numpy/scipy only (python-control is a test
dependency); ``tests/test_uio_analysis.py`` checks each against python-control
(``frequency_response``, ``dcgain``, ``norm(sys, 2)``, ``series``, ``obsv``, ``dlyap``) or,
where python-control needs slycot (``balred``, ``gram``, ``minreal``), against the
defining properties, on seeded random stable systems and on the shipped bank.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

# Relative tolerance of every numerical rank decision of the package (singular values
# below RANK_TOL * largest are zero). Decoupled gains come out ~1e-12, sensitive ones
# ~1e-3 and more, so any value in between gives the same decisions.
RANK_TOL = 1e-9


def normalise_columns(matrix: np.ndarray) -> np.ndarray:
    """Columns scaled to unit 2-norm (zero columns kept), so ranks do not depend on units."""
    norms = np.linalg.norm(matrix, axis=0)
    return matrix / np.where(norms > 0, norms, 1.0)


def numerical_rank(matrix: np.ndarray, tol: float = RANK_TOL) -> tuple[int, np.ndarray]:
    """Rank of ``matrix`` with singular values below ``tol * largest`` taken as zero.

    Returns the rank and the singular values (for error messages and the report).
    """
    if matrix.size == 0:
        return 0, np.zeros(0)
    singular_values = np.linalg.svd(matrix, compute_uv=False)
    if singular_values[0] == 0:
        return 0, singular_values
    return int(np.sum(singular_values > tol * singular_values[0])), singular_values


@dataclass(frozen=True)
class RankCondition:
    """Existence condition 1 of a UIO: rank(C E1) = rank(E1) (paper, after eq. 16).

    Ranks are taken on unit-norm columns of E1 (units of the unknown inputs do not
    matter) with relative tolerance ``tol``; ``smallest_singular_value`` of C E1 on those
    columns is the conditioning of the decoupling (H grows like its inverse).
    """

    rank_E1: int
    rank_CE1: int
    singular_values_CE1: np.ndarray
    tol: float

    @property
    def holds(self) -> bool:
        return self.rank_E1 == self.rank_CE1

    @property
    def smallest_singular_value(self) -> float:
        if self.rank_E1 == 0:
            return 1.0
        return float(self.singular_values_CE1[self.rank_E1 - 1]) \
            if self.singular_values_CE1.size >= self.rank_E1 else 0.0


def rank_condition(C: np.ndarray, E1: np.ndarray, tol: float = RANK_TOL) -> RankCondition:
    """Check rank(C E1) = rank(E1) on column-normalised E1."""
    E1n = normalise_columns(E1)
    rank_e, _ = numerical_rank(E1n, tol)
    rank_ce, sv_ce = numerical_rank(C @ E1n, tol)
    return RankCondition(rank_e, rank_ce, sv_ce, tol)


def observable_basis(A: np.ndarray, C: np.ndarray, tol: float = RANK_TOL) -> np.ndarray:
    """Orthonormal basis (columns) of the observable subspace of (C, A).

    Orthogonal Krylov staircase on (M^T, C^T) with M = (A - I) / ||A - I|| (the dual of
    the controllability staircase). The shift does not change the Krylov subspace, but at
    fast sampling A = I + O(w Ts): the raw powers of A would add directions of size
    (w Ts)^k ~ 1e-3^k, which a relative tolerance cannot tell from rounding.
    """
    n = A.shape[0]
    shifted = A - np.eye(n)
    norm = np.linalg.norm(shifted, 2)
    shifted = shifted / norm if norm > 0 else shifted
    scale = max(np.linalg.norm(C, 2), 1.0)
    basis = np.zeros((n, 0))
    new = C.T
    while basis.shape[1] < n:
        for _ in range(2):  # twice: re-orthogonalisation keeps the basis orthonormal
            new = new - basis @ (basis.T @ new)
        if new.size == 0:
            break
        u, s, _ = np.linalg.svd(new, full_matrices=False)
        k = int(np.sum(s > tol * scale))
        if k == 0:
            break
        # QR keeps the basis orthonormal to rounding: directions found late are ~1e-6 of
        # the vectors they came from, and 1e-12 of non-orthogonality makes V^T F V a
        # non-similar map (a 1e-10 leak of a decoupled fault, measured)
        basis = np.linalg.qr(np.hstack([basis, u[:, :k]]))[0]
        new = shifted.T @ u[:, :k]
    return basis


def orthogonal_complement(basis: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the complement of span(basis) (basis orthonormal)."""
    n, k = basis.shape
    if k == 0:
        return np.eye(n)
    u, _, _ = np.linalg.svd(basis, full_matrices=True)
    return u[:, k:]


@dataclass(frozen=True)
class Detectability:
    """PBH test of (C, A): the eigenvalues lambda where [lambda I - A; C] loses rank.

    ``unobservable_modes`` are the eigenvalues of A on its unobservable subspace;
    ``pbh_margins`` the smallest singular value of the (unit-scaled) PBH matrix at each
    eigenvalue of A. Detectable = every unobservable mode strictly inside the unit circle.
    """

    eigenvalues: np.ndarray
    pbh_margins: np.ndarray
    unobservable_modes: np.ndarray
    observable_dimension: int

    @property
    def detectable(self) -> bool:
        return bool(np.all(np.abs(self.unobservable_modes) < 1 - 1e-12))

    @property
    def max_unobservable_modulus(self) -> float:
        return float(np.max(np.abs(self.unobservable_modes), initial=0.0))


def pbh_detectability(A: np.ndarray, C: np.ndarray, tol: float = RANK_TOL) -> Detectability:
    """Detectability of (C, A) by the PBH rank test and the observable staircase."""
    n = A.shape[0]
    eigenvalues = np.linalg.eigvals(A)
    scale = max(np.linalg.norm(A, 2), np.linalg.norm(C, 2), 1.0)
    margins = np.array([np.linalg.svd(np.vstack([lam * np.eye(n) - A, C]) / scale,
                                      compute_uv=False)[-1] for lam in eigenvalues])
    observable = observable_basis(A, C, tol)
    unobservable = orthogonal_complement(observable)
    modes = np.linalg.eigvals(unobservable.T @ A @ unobservable) if unobservable.shape[1] \
        else np.zeros(0, complex)
    return Detectability(eigenvalues, margins, modes, observable.shape[1])


def observable_realisation(A, B, C, D, tol: float = RANK_TOL):
    """The observable part of (A, B, C, D): same input-output map, unobservable modes gone.

    With V = [V_o, V_u] orthonormal and span(V_u) the A-invariant unobservable subspace,
    V_o^T A V_u = 0 and C V_u = 0, so x_o = V_o^T x obeys x_o+ = (V_o^T A V_o) x_o +
    V_o^T B w, r = (C V_o) x_o + D w exactly. Returns (A_o, B_o, C_o, D, V_o).
    """
    basis = observable_basis(A, C, tol)
    return basis.T @ A @ basis, basis.T @ B, C @ basis, D, basis


def gramian_factor(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """S with S S^T = sum_k A^k B B^T A^kT (the gramian), without forming the gramian.

    Squared Smith iteration on the factor, S <- [S, A_j S], A_j <- A_j^2, re-compressed
    by QR at every step: the factor keeps the accuracy that solving for the gramian and
    taking its square root loses (which squares its condition number).
    """
    n = A.shape[0]
    factor = B.copy()
    power = A.copy()
    for _ in range(64):
        stacked = np.hstack([factor, power @ factor])
        factor = np.linalg.qr(stacked.T, mode='r').T[:, :n] if stacked.shape[1] > n \
            else stacked
        power = power @ power
        if np.linalg.norm(power, 1) < 1e-18:
            break
    return factor


def balanced_realisation(A, B, C, D, input_scale: np.ndarray, tol: float = 1e-13):
    """Balanced minimal realisation (square-root method) of a stable (A, B, C, D).

    Gramians are taken with input column i scaled by ``input_scale[i]`` (a physical size
    of that input), so inputs in N and in m/s weigh alike. Hankel singular values below
    ``tol * max(largest, 1)`` are dropped: that removes exactly uncontrollable and
    unobservable parts (a blind generator becomes order 0) and changes the map by at most
    twice their sum. Internal cancellations of an ill-conditioned UIO (huge H) disappear,
    so every state has a comparable size. Returns (A_b, B_b, C_b, D, hankel_values).
    """
    n = A.shape[0]
    if n == 0:
        return A, B, C, D, np.zeros(0)
    factor_c = gramian_factor(A, B * input_scale)
    factor_o = gramian_factor(A.T, C.T)
    u, hankel, vt = np.linalg.svd(factor_o.T @ factor_c)
    k = int(np.sum(hankel > tol * max(hankel[0], 1.0)))
    root = np.sqrt(hankel[:k])
    transform = factor_c @ vt[:k].T / root
    inverse = (u[:, :k] / root).T @ factor_o.T
    return inverse @ A @ transform, inverse @ B, C @ transform, D, hankel


def frequency_response(system, frequencies_hz: np.ndarray, sample_time: float) -> np.ndarray:
    """G(e^{j w Ts}) = C (zI - A)^{-1} B + D for each frequency; shape (n_f, p, n_w)."""
    A, B, C, D = system
    z_values = np.exp(2j * np.pi * np.asarray(frequencies_hz, float) * sample_time)
    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D, (z_values.size,) + D.shape).astype(complex)
    # one stacked solve for every frequency: the same LAPACK solve per matrix as a loop
    # (bit-identical, tests/test_uio_analysis.py) at a tenth of the time; the bank's
    # design makes ~120 of these (0.67 s of its 0.72 s with the loop)
    pencil = z_values[:, None, None] * np.eye(n) - A
    return D + C @ np.linalg.solve(pencil, np.broadcast_to(B, (z_values.size,) + B.shape))


def dc_gain(system) -> np.ndarray:
    """G(1), the gain to constant inputs (the system must have no pole at z = 1)."""
    return frequency_response(system, np.zeros(1), 1.0)[0].real


def band_peak_gain(system, band_hz: tuple[float, float], sample_time: float,
                   points: int = 400) -> np.ndarray:
    """Per input column: max over a log grid of the band of the 2-norm of G(e^{jwTs}) w.

    Shape (n_w,): the worst-case amplification of a sinusoid of unit amplitude on that
    input, over the band (an H-infinity norm restricted to the band, column by column).
    """
    grid = np.geomspace(band_hz[0], band_hz[1], points)
    response = frequency_response(system, grid, sample_time)
    return np.max(np.linalg.norm(response, axis=1), axis=0)


def h2_norm(system) -> float:
    """H2 norm: RMS of the output per unit-variance white noise on every input channel."""
    A, B, C, D = system
    total = float(np.sum(D * D))
    if A.shape[0]:
        gramian = solve_discrete_lyapunov(A, B @ B.T)
        total += float(np.trace(C @ gramian @ C.T))
    return float(np.sqrt(max(total, 0.0)))


def series(first, second):
    """``second`` driven by the output of ``first`` (state [x_first; x_second])."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1


def structure_matrix(gains: np.ndarray, threshold: float) -> np.ndarray:
    """Sensitive (True) where a gain exceeds ``threshold`` times the largest gain of that
    fault over all residuals (column-relative, so faults in N and in m/s compare)."""
    column_max = np.max(gains, axis=0, keepdims=True)
    return gains > threshold * np.where(column_max > 0, column_max, np.inf)


def slowest_time_constant(A: np.ndarray, sample_time: float) -> float:
    """Time constant (s) of the slowest pole, -Ts / ln|lambda|; 0 for a static map."""
    if A.shape[0] == 0:
        return 0.0
    radius = float(np.max(np.abs(np.linalg.eigvals(A))))
    if radius == 0:
        return sample_time
    if radius >= 1:
        return float('inf')
    return -sample_time / np.log(radius)
