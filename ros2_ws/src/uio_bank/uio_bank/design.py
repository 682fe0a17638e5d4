"""Synthesis of one unknown input observer (paper eq. 11-16) and its residual generator.

Model ``x(k+1) = A x + B u + E1 f1 + E2 f2``, ``y = C x``. The UIO

    z(k+1) = F z(k) + T B u(k) + K y(k),    x_hat(k) = z(k) + H y(k)
    r(k)   = y(k) - C x_hat(k) = (I - C H) y(k) - C z(k)

with ``H = E1 (C E1)^+``, ``T = I - H C``, ``F = T A - K1 C``, ``K = K1 + F H`` has error
``e(k+1) = F e(k) + T E2 f2(k)`` whatever f1 is (eq. 15). (The paper calls H "L" in eq.
11-16; H is the symbol of Chen & Patton and of the issue.)

Existence: rank(C E1) = rank(E1) and (C, T A) detectable. K1 is chosen by a stated
method on the observable part of (C, T A): ``'riccati'`` (steady-state Kalman gain of the
dual, weights q I on the state and r I on the outputs) or ``'place'`` (real poles
``exp(-w (1 + 0.1 k) Ts)``, k = 0.., at bandwidth w rad/s). Unobservable modes of
(C, T A) on the unit circle (velocity outputs and unknown forces give z = 1: a constant
force only shifts the static drift) are invisible in r; the residual generator is
realised on the observable part, so every pole of what runs is strictly inside the unit
circle, and then balanced (the near-parallel decouplings of the robust bank have
||H|| ~ 3e3 and ||K|| ~ 1e6, whose cancellations a balanced form avoids). Modes outside
the unit circle are rejected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_discrete_are

from uio_bank.analysis import (
    RANK_TOL,
    Detectability,
    RankCondition,
    balanced_realisation,
    observable_basis,
    pbh_detectability,
    rank_condition,
)

K1_METHODS = ('riccati', 'place')
# |lambda| of an unobservable mode counted as "on the unit circle" (tolerated, removed)
UNIT_CIRCLE_TOL = 1e-9


class UIODesignError(ValueError):
    """A UIO that cannot exist or is not stable; the message names the condition and numbers."""


@dataclass(frozen=True)
class ResidualGenerator:
    """``xi(k+1) = A xi + B w``, ``r = C xi + D w`` with ``w = [y (p); u (m)]``.

    ``r`` is the residual y - C x_hat in the units of y (m/s). Order may be 0.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def order(self) -> int:
        return self.A.shape[0]

    @property
    def as_tuple(self):
        return self.A, self.B, self.C, self.D

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A) if self.order else np.zeros(0, complex)

    def split(self, n_outputs: int):
        """(y-part, u-part) as two (A, B, C, D) tuples."""
        return ((self.A, self.B[:, :n_outputs], self.C, self.D[:, :n_outputs]),
                (self.A, self.B[:, n_outputs:], self.C, self.D[:, n_outputs:]))


@dataclass(frozen=True)
class UIODesign:
    """One UIO with the paper's symbols; see the module docstring for the equations.

    ``A, B, C, E1`` are the (possibly augmented, eq. 25) model it was designed for;
    ``generator`` the residual generator: projected on the observable part of (C, T A)
    (``observable_basis`` V_o, z_o = V_o^T z), then put in balanced minimal form
    (``hankel_values`` before truncation). ``notes`` say what was tolerated.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    E1: np.ndarray
    H: np.ndarray
    T: np.ndarray
    F: np.ndarray
    K1: np.ndarray
    K: np.ndarray
    generator: ResidualGenerator
    observable_basis: np.ndarray
    hankel_values: np.ndarray
    rank: RankCondition
    detectability: Detectability
    k1_method: str
    notes: tuple[str, ...] = field(default=())

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]


def _riccati_gain(A_o, C_o, process_weight, noise_weight):
    n, p = A_o.shape[0], C_o.shape[0]
    Q = process_weight * np.eye(n)
    R = noise_weight * np.eye(p)
    try:
        P = solve_discrete_are(A_o.T, C_o.T, Q, R)
    except (ValueError, np.linalg.LinAlgError) as error:
        # scipy's QZ ordering fails when the Hamiltonian pencil has eigenvalues too close
        # to the unit circle: lightly damped modes (|z| within ~1e-5 of 1) and a large r
        radius = float(np.max(np.abs(np.linalg.eigvals(A_o)), initial=0.0))
        reason = ' '.join(str(error).split()).rstrip('.')
        raise UIODesignError(
            f'riccati K1 failed on the {n}-state observable part of (C, T A) (spectral '
            f'radius {radius:.6g}, q = {process_weight:g}, r = {noise_weight:g}): {reason}; '
            f'k1_method place or a smaller noise weight may work') from None
    return A_o @ P @ C_o.T @ np.linalg.inv(C_o @ P @ C_o.T + R)


def _placed_gain(A_o, C_o, bandwidth_rad_s, sample_time):
    # here, not at the top: scipy.signal costs a process ~0.75 s to import, and the
    # default K1 (riccati) does not need it
    from scipy.signal import place_poles
    n = A_o.shape[0]
    poles = np.exp(-bandwidth_rad_s * (1 + 0.1 * np.arange(n)) * sample_time)
    try:
        return place_poles(A_o.T, C_o.T, poles).gain_matrix.T
    except ValueError as error:   # e.g. more repeated poles than outputs
        reason = ' '.join(str(error).split()).rstrip('.')
        raise UIODesignError(f'place K1 failed on the {n}-state observable part of (C, T A) '
                             f'at {bandwidth_rad_s:g} rad/s: {reason}') from None


def _positive(value) -> bool:
    """A finite number > 0 (None, NaN, inf and non-numbers are not)."""
    number = isinstance(value, (int, float, np.integer, np.floating))
    return number and not isinstance(value, bool) and bool(np.isfinite(value) and value > 0)


def design_uio(A: np.ndarray, B: np.ndarray, C: np.ndarray, E1: np.ndarray, *,
               k1_method: str, process_weight: float | None = None,
               noise_weight: float | None = None, bandwidth_rad_s: float | None = None,
               sample_time: float | None = None, tol: float = RANK_TOL) -> UIODesign:
    """Design the UIO decoupled from ``E1`` (columns = unknown-input directions).

    ``k1_method`` ``'riccati'`` needs ``process_weight`` q and ``noise_weight`` r,
    ``'place'`` needs ``bandwidth_rad_s`` and ``sample_time`` (s); the other method's
    knobs are ignored. There are no default values: the shipped ones are the ``uio.k1_*``
    keys of the parameter file (one source of truth; ``bank.DesignSettings`` reads them).
    ``E1`` may have zero columns (a plain observer). Raises :class:`UIODesignError` when
    rank(C E1) != rank(E1), when (C, T A) has an unobservable mode outside the unit
    circle, or when the chosen K1 leaves a pole on or outside it.
    """
    A, B, C = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C))
    E1 = np.asarray(E1, float).reshape(A.shape[0], -1)
    n, p = A.shape[0], C.shape[0]
    if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n:
        raise UIODesignError(f'inconsistent shapes: A {A.shape}, B {B.shape}, C {C.shape}')
    if not all(np.all(np.isfinite(M)) for M in (A, B, C, E1)):
        raise UIODesignError('model matrices contain NaN or inf')
    if k1_method not in K1_METHODS:
        raise UIODesignError(f'k1_method {k1_method!r} is not one of {", ".join(K1_METHODS)}')
    if k1_method == 'riccati' and not (_positive(process_weight) and _positive(noise_weight)):
        raise UIODesignError(f'riccati weights must be positive, got q = {process_weight}, '
                             f'r = {noise_weight}')
    if k1_method == 'place' and not (_positive(bandwidth_rad_s) and _positive(sample_time)):
        raise UIODesignError(f'place needs bandwidth_rad_s > 0 and sample_time > 0, got '
                             f'{bandwidth_rad_s} and {sample_time}')

    rank = rank_condition(C, E1, tol)
    if not rank.holds:
        raise UIODesignError(
            f'rank condition fails: rank(C E1) = {rank.rank_CE1} != rank(E1) = {rank.rank_E1} '
            f'(singular values of C E1 on unit-norm columns: '
            f'{np.array2string(rank.singular_values_CE1, precision=3)}, tolerance {tol:g})')

    H = E1 @ np.linalg.pinv(C @ E1) if E1.shape[1] else np.zeros((n, p))
    T = np.eye(n) - H @ C
    TA = T @ A
    detectability = pbh_detectability(TA, C, tol)
    outside = detectability.unobservable_modes[
        np.abs(detectability.unobservable_modes) > 1 + UNIT_CIRCLE_TOL]
    if outside.size:
        raise UIODesignError(
            f'(C, T A) is not detectable: unobservable mode(s) '
            f'{np.array2string(outside, precision=6)} with |z| = '
            f'{np.array2string(np.abs(outside), precision=6)} > 1 (PBH test)')
    notes = []
    on_circle = detectability.unobservable_modes[
        np.abs(detectability.unobservable_modes) >= 1 - UNIT_CIRCLE_TOL]
    if on_circle.size:
        notes.append(f'{on_circle.size} unobservable mode(s) of (C, T A) on the unit circle '
                     f'(at {np.array2string(on_circle, precision=6)}): not in the residual, '
                     f'removed by the observable-part realisation')

    basis = observable_basis(TA, C, tol)
    A_o, C_o = basis.T @ TA @ basis, C @ basis
    if k1_method == 'riccati':
        K1_o = _riccati_gain(A_o, C_o, process_weight, noise_weight)
    else:
        K1_o = _placed_gain(A_o, C_o, bandwidth_rad_s, sample_time)
    K1 = basis @ K1_o  # acts only on the observable part, so V_u stays F-invariant
    F = TA - K1 @ C
    K = K1 + F @ H

    # Residual generator on w = [y; u], projected on the observable part of (C, F).
    B_w = np.hstack([K, T @ B])
    D_w = np.hstack([np.eye(p) - C @ H, np.zeros((p, B.shape[1]))])
    A_r = basis.T @ F @ basis
    radius = float(np.max(np.abs(np.linalg.eigvals(A_r)), initial=0.0))
    if radius >= 1:
        raise UIODesignError(f'K1 ({k1_method}) leaves the residual generator unstable: '
                             f'spectral radius {radius:.9f} >= 1')
    # Balanced minimal form of what runs, with each input at a typical size: y at 1 m/s,
    # u_i at the force that moves the state by 1 (m, m/s) per sample, 1 / ||B_i||
    # (2.5e6 N here), so a truncated state can cost neither y nor u any accuracy.
    column_norms = np.linalg.norm(B, axis=0)
    input_scale = np.concatenate([np.ones(p), 1.0 / np.where(column_norms > 0,
                                                             column_norms, 1.0)])
    A_b, B_b, C_b, D_b, hankel = balanced_realisation(A_r, basis.T @ B_w, -C @ basis, D_w,
                                                      input_scale)
    generator = ResidualGenerator(A_b, B_b, C_b, D_b)
    return UIODesign(A=A, B=B, C=C, E1=E1, H=H, T=T, F=F, K1=K1, K=K,
                     generator=generator, observable_basis=basis, hankel_values=hankel,
                     rank=rank,
                     detectability=detectability, k1_method=k1_method, notes=tuple(notes))


def augment_sensor_fault(A: np.ndarray, B: np.ndarray, C: np.ndarray, sensor: int,
                         sample_time: float):
    """Eq. 24-25: the fault of sensor ``sensor`` (0-based) as an extra state.

    ``f(k+1) = f(k) + Ts zeta(k)``, ``y = C x + e_j f``. Returns (A_a, B_a, C_a, E_zeta,
    lift) where ``lift`` (n+1 x n) embeds a state-space direction (e.g. B_d) in the
    augmented state.
    """
    n, p = A.shape[0], C.shape[0]
    if not 0 <= sensor < p:
        raise UIODesignError(f'sensor index {sensor} is not in 0..{p - 1}')
    A_a = np.block([[A, np.zeros((n, 1))], [np.zeros((1, n)), np.ones((1, 1))]])
    B_a = np.vstack([B, np.zeros((1, B.shape[1]))])
    e_j = np.zeros((p, 1))
    e_j[sensor] = 1.0
    C_a = np.hstack([C, e_j])
    E_zeta = np.zeros((n + 1, 1))
    E_zeta[n] = sample_time
    lift = np.vstack([np.eye(n), np.zeros((1, n))])
    return A_a, B_a, C_a, E_zeta, lift
