"""Running the bank: one vectorised step per sample, or a whole record at once.

Both run the observable-part residual generators of :mod:`uio_bank.design`, stacked
block-diagonally, from zero initial state. Timing (contract): the residual at k uses y_k,
u_k's feedthrough (none: D_u = 0) and the state built from samples < k; the update to k+1
uses (y_k, u_k) with u_k the commanded force.

Lost samples (a gap in the stamps) are bridged, not stepped across: the observers run
over the missing samples on the straight line between the inputs before and after the
gap (sil_common.arrays.gap_inputs), and no residual is made for them. Stepping across a gap (the
state of k-1 updated with the inputs of k+g) leaves the observer in a state the building
never had: in a 40 s El Centro run with gaps of 1-3 samples every ~0.2 s it made
residual errors of 5e-3 m/s and the supervisor named sensor_3 in a fault-free building;
bridged, the error stays at 1e-4 m/s, the sensor noise (docs/supervisor.md "Lost samples").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag, schur

from sil_common.arrays import all_finite, gap_inputs
from sil_common.parameters import import_compiled
from uio_bank.bank import BankDesign


class ResidualBank:
    """All observers of ``bank`` in one state vector; ``step`` costs two mat-vecs."""

    def __init__(self, bank: BankDesign, observers: tuple[int, ...] | None = None):
        """``observers``: numbers (from 1) to run, all by default; ``step`` returns their
        residuals in that order."""
        numbers = tuple(range(1, bank.n_observers + 1)) if observers is None else observers
        for number in numbers:
            if not 1 <= number <= bank.n_observers:
                raise ValueError(f'observer {number} is not in 1..{bank.n_observers}')
        self.observers = numbers
        generators = [bank.observers[number - 1].design.generator for number in numbers]
        self.n_outputs = bank.n_outputs
        self.n_inputs = bank.n_inputs
        self.n_observers = len(generators)
        n_w = self.n_outputs + self.n_inputs
        self._A = block_diag(*[g.A.reshape(g.order, g.order) for g in generators])
        self._B = np.vstack([g.B.reshape(g.order, n_w) for g in generators])
        self._C = block_diag(*[g.C.reshape(self.n_outputs, g.order) for g in generators])
        self._D = np.vstack([g.D for g in generators])
        self._state = np.zeros(self._A.shape[0])
        self._w = np.zeros(n_w)

    @property
    def order(self) -> int:
        return self._A.shape[0]

    def reset(self) -> None:
        """Back to the zero initial state of every observer."""
        self._state[:] = 0.0

    def bridge(self, before, after, missing: int) -> None:
        """Run the observers over ``missing`` lost samples between the samples whose
        :meth:`step` arguments were ``before`` (y, u) and are ``after``, on the straight
        line between them (sil_common.arrays.gap_inputs); lost samples have no residuals."""
        for w in gap_inputs(np.concatenate(before), np.concatenate(after), missing):
            self._state = self._A @ self._state + self._B @ w

    def step(self, y, u) -> list[np.ndarray]:
        """Residuals r_k (one length-p array per observer, m/s) from y_k and u_k.

        Raises ValueError (and keeps the state) on wrong lengths or non-finite input.
        """
        return list(self.step_flat(y, u).reshape(self.n_observers, self.n_outputs))

    def step_flat(self, y, u) -> np.ndarray:
        """:meth:`step`'s residuals as one array, observer after observer (n_obs * p): the
        one-node bank's /uio/residuals row without splitting and joining it again."""
        w = self.inputs(y, u)
        residual = self._C @ self._state + self._D @ w
        self._state = self._A @ self._state + self._B @ w
        return residual

    def inputs(self, y, u) -> np.ndarray:
        """w_k = [y_k; u_k] of a step (the bank's own buffer), or ValueError on wrong
        lengths or non-finite values."""
        w = self._w
        p = self.n_outputs
        try:
            w[:p] = y
            w[p:] = u
        except ValueError:
            raise ValueError(f'step needs y of length {p} and u of length {self.n_inputs}, '
                             f'got {np.shape(y)} and {np.shape(u)}') from None
        if not all_finite(w):
            raise ValueError('step got a non-finite measurement or command')
        return w


def residual_bank(bank: BankDesign, observers: tuple[int, ...] | None = None, *,
                  compiled: bool = False) -> ResidualBank:
    """The :class:`ResidualBank` of ``bank`` (``observers``: as there); ``compiled``
    (``compiled_cores``): its compiled twin, uio_bank.compiled."""
    if compiled:
        return import_compiled('uio_bank.compiled').CompiledResidualBank(bank, observers)
    return ResidualBank(bank, observers)


def fill_gaps(time_ns, sample_time_ns: int, *records):
    """Records with lost samples on the full sample grid: (rows, filled records).

    ``time_ns`` (N,) increasing stamps on the grid of ``sample_time_ns``; each record
    (N, n) gets the rows of every gap from sil_common.arrays.gap_inputs; ``rows`` (N,) are where
    the given samples sit in the filled records. Running the bank over the filled record
    and keeping ``rows`` is what the node's per-sample bridging computes.
    """
    time_ns = np.asarray(time_ns, dtype=np.int64)
    step = np.round(np.diff(time_ns) / sample_time_ns).astype(np.int64)
    if np.any(step < 1):
        raise ValueError('fill_gaps needs increasing stamps')
    rows = np.concatenate([[0], np.cumsum(step)])
    filled = []
    for record in records:
        record = np.asarray(record, dtype=float)
        out = np.empty((int(rows[-1]) + 1,) + record.shape[1:])
        out[rows] = record
        for k in np.flatnonzero(step > 1):
            out[rows[k] + 1:rows[k + 1]] = gap_inputs(record[k], record[k + 1], step[k] - 1)
        filled.append(out)
    return rows, filled


def _check_record(measurement, command, p: int, m: int):
    measurement = np.asarray(measurement, float)
    command = np.asarray(command, float)
    if measurement.ndim != 2 or measurement.shape[1] != p:
        raise ValueError(f'measurement must be (N, {p}), got {measurement.shape}')
    if command.shape != (measurement.shape[0], m):
        raise ValueError(f'command must be ({measurement.shape[0]}, {m}), got {command.shape}')
    if not (np.isfinite(measurement).all() and np.isfinite(command).all()):
        raise ValueError('measurement or command contains NaN or inf')
    return np.hstack([measurement, command])


def _schur_blocks(S: np.ndarray) -> list[tuple[int, int]]:
    """(start, size) of the 1x1 and 2x2 diagonal blocks of a real Schur form."""
    blocks, i, n = [], 0, S.shape[0]
    while i < n:
        size = 2 if i + 1 < n and S[i + 1, i] != 0.0 else 1
        blocks.append((i, size))
        i += size
    return blocks


@dataclass(frozen=True)
class _Prepared:
    """A generator in real Schur coordinates, ready for the batch recursion."""

    S: np.ndarray                 # real Schur form of A
    drive: np.ndarray             # Z^T B (n x (p+m))
    output: np.ndarray            # C Z (p x n)
    feedthrough: np.ndarray       # D
    blocks: tuple                 # (start, size, eigenvalue, eigenvectors or None)


_PREPARED: dict[int, tuple[object, _Prepared]] = {}


def _prepare(generator) -> _Prepared:
    """Schur form and block eigenvectors of one generator, computed once per generator."""
    cached = _PREPARED.get(id(generator))
    if cached is not None and cached[0] is generator:
        return cached[1]
    n = generator.order
    S, Z = schur(generator.A, output='real') if n else (np.zeros((0, 0)), np.zeros((0, 0)))
    blocks = []
    for i, size in _schur_blocks(S):
        if size == 1:
            blocks.append((i, 1, S[i, i], None))
        else:
            eigenvalues, V = np.linalg.eig(S[i:i + 2, i:i + 2])
            blocks.append((i, 2, eigenvalues[0], (V, np.linalg.inv(V))))
    prepared = _Prepared(S, Z.T @ generator.B, generator.C @ Z, generator.D, tuple(blocks))
    if len(_PREPARED) > 64:
        _PREPARED.clear()
    _PREPARED[id(generator)] = (generator, prepared)
    return prepared


def _run_generator(generator, w: np.ndarray) -> np.ndarray:
    """Exact zero-state response of one generator to the record ``w`` (N, p+m).

    Real Schur form A = Z S Z^T (orthogonal, so no conditioning loss, unlike a modal
    form of the whole generator), then back-substitution over the diagonal blocks of S
    from the last one up; each block is one first-order recursion run by scipy's lfilter
    (a C loop): a real pole directly, a complex pair in the eigenvector basis of its 2x2
    block, where its two states are conjugates (a second-order direct form would
    amplify rounding by ~1/((1 - |z|) angle) for poles near 1). The state at k is built
    from samples < k (``xi(0) = 0``).
    """
    # here, not at the top: the nodes step sample by sample and never need scipy.signal,
    # which costs a process ~0.75 s to import
    from scipy.signal import lfilter
    prepared = _prepare(generator)
    wt = np.ascontiguousarray(w.T)
    out = prepared.feedthrough @ wt
    n = generator.order
    if n == 0:
        return out.T
    S = prepared.S
    drive = prepared.drive @ wt   # rows are states, contiguous in time
    states = np.zeros_like(drive)
    for i, size, eigenvalue, vectors in reversed(prepared.blocks):
        j = i + size
        forcing = drive[i:j] + S[i:j, j:] @ states[j:] if j < n else drive[i:j]
        if vectors is None:
            states[i] = lfilter([0.0, 1.0], [1.0, -eigenvalue], forcing[0])
            continue
        V, V_inv = vectors
        first = lfilter([0.0, 1.0], [1.0, -eigenvalue], V_inv[0] @ forcing)
        states[i:j] = 2.0 * np.real(V[:, [0]] * first)
    return (out + prepared.output @ states).T


def run_bank(bank: BankDesign, measurement, command) -> list[np.ndarray]:
    """Residuals of every observer over a whole record: list of (N, p) arrays (m/s).

    ``measurement`` (N, p) y_k and ``command`` (N, m) u_k; equals N calls of
    :meth:`ResidualBank.step` from the zero state.
    """
    w = _check_record(measurement, command, bank.n_outputs, bank.n_inputs)
    return [_run_generator(o.design.generator, w) for o in bank.observers]


def known_input(actuator: str, command, measured_force):
    """The bank's known input u (N): the commanded forces with ideal actuators (the paper:
    the actuator applies them exactly), the load cells' measured damper forces with MR
    dampers (``building.actuator: mr``: the command is a voltage, and the force the
    dampers really apply is what the plant model needs; a damper that produces the wrong
    force then leaves the bank consistent, which the damper-model residual sees instead,
    uio_bank.damper_residual). Per sample or a whole record alike."""
    if actuator == 'ideal':
        return command
    if actuator == 'mr':
        return measured_force
    raise ValueError(f'actuator must be ideal or mr, got {actuator!r}')
