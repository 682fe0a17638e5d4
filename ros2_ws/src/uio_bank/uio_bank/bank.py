"""The bank of the paper (section IV) and the robust variant, sized by the model.

Numbering (p sensors = n stories, m dampers; m + p + 2 observers, 8 on the paper's
3-story, 3-damper building): observers 1..m decoupled from actuator i, m+1 from the
ground motion, m+2..m+1+p from sensor j (augmented state, eq. 24-25), m+p+2 the last one.

``'both'``: the robust bank's observers 1..m+p+2, then the paper bank's as m+p+3..2(m+p+2)
(:class:`CombinedBank`): one structure matrix, the two stacked; the paper rows that see the
ground motion are used while the building is quiet only (the supervisor gives them no
threshold while it shakes), so sensor 1 and damper 1, alike in the robust bank, are told
apart by the paper rows in a quiet building.

``'paper'``: exactly the paper's unknown inputs; the last observer is decoupled from all
dampers (E1 = B). When rank(C B) = p (p = m velocity outputs, as in the paper) this
leaves no residual (C T = 0): it is blind and marked unusable. Every observer but m+1
sees the ground motion.
``'robust'``: every observer is also decoupled from the ground motion (E1 gets B_d), so a
fault during an earthquake is isolated by the same rows. On the paper's building the
ground acceleration acts exactly like damper forces (B_d = B L_u^-1 M 1: 1 m/s^2 =
(-18, -12, -6) kN), so decoupling from all dampers already decouples from it and is
blind either way; the robust bank's last observer is a plain observer (E1 empty)
instead, sensitive to everything: the only row that sees the ground motion, which makes
it isolable too.

Fault inputs and units: ``actuator_i`` an additive damper force (N) on column i of B,
``sensor_j`` an additive error of sensor j (m/s), ``ground_motion`` the ground
acceleration (m/s^2) through B_d. Gains are from these inputs to the residual (m/s).

Cores take arrays and scalars: :func:`design_bank` a :class:`DiscreteModel` (A, B, B_d,
C, sample_time) and a :class:`DesignSettings`; :func:`bank_from_parameters` is the one
adapter from the parameter file.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from sil_common.model import DiscreteModel, load_model
from sil_common.parameters import ParameterError, get_float, get_float_list, get_str
from uio_bank.analysis import (
    band_peak_gain,
    dc_gain,
    h2_norm,
    series,
    slowest_time_constant,
    structure_matrix,
)
from uio_bank.design import (
    K1_METHODS,
    UIODesign,
    UIODesignError,
    augment_sensor_fault,
    design_uio,
)

BANK_KINDS = ('paper', 'robust', 'both')
# the banks 'both' stacks, in its row order (robust rows first, then the paper's)
COMBINED_KINDS = ('robust', 'paper')
GROUND_MOTION = 'ground_motion'


def fault_names(n_dampers: int, n_sensors: int) -> tuple[str, ...]:
    return (tuple(f'actuator_{i}' for i in range(1, n_dampers + 1))
            + tuple(f'sensor_{j}' for j in range(1, n_sensors + 1)) + (GROUND_MOTION,))


def check_band(band_hz, sample_time: float | None = None) -> None:
    """``[low, high]`` with 0 < low < high (<= Nyquist of ``sample_time`` s, if given),
    else a one-line ParameterError."""
    nyquist_hz = 0.5 / sample_time if sample_time else np.inf
    if len(band_hz) != 2 or not 0 < band_hz[0] < band_hz[1] <= nyquist_hz:
        limit = f' <= {nyquist_hz:g} Hz (Nyquist)' if sample_time else ''
        raise ParameterError(f'parameter uio.band_hz: need [low, high] with 0 < low < '
                             f'high{limit}, got {list(band_hz)}')


@dataclass(frozen=True, kw_only=True)
class DesignSettings:
    """How the bank is designed and analysed; the ``uio.*`` keys of the parameter file.

    No field has a default: the values live in the parameter file alone
    (:meth:`from_parameters`); a notebook builds one by name. ``kind`` 'paper' | 'robust' |
    'both' (``uio.bank``); ``k1_method`` 'riccati' (needs ``process_weight`` q and
    ``noise_weight`` r, ``uio.k1_process_weight``/``uio.k1_noise_weight``) | 'place'
    (needs ``bandwidth_rad_s``, ``uio.k1_bandwidth_rad_s``); ``structure_threshold``
    (sensitive if the band gain > this x the largest over observers); ``band_hz`` (low,
    high) of the gains; ``measurement_noise_std_m_s`` the sensor noise std (m/s) of the
    residual RMS and fault-to-noise figures.
    """

    kind: str
    k1_method: str
    process_weight: float | None
    noise_weight: float | None
    bandwidth_rad_s: float | None
    structure_threshold: float
    band_hz: tuple[float, float]
    measurement_noise_std_m_s: float

    def __post_init__(self):
        if self.kind not in BANK_KINDS:
            raise ParameterError(f'parameter uio.bank: {self.kind!r} is not one of '
                                 f'{", ".join(BANK_KINDS)}')
        if self.k1_method not in K1_METHODS:
            raise ParameterError(f'parameter uio.k1_method: {self.k1_method!r} is not one of '
                                 f'{", ".join(K1_METHODS)}')
        knobs = {'k1_process_weight': self.process_weight,
                 'k1_noise_weight': self.noise_weight,
                 'k1_bandwidth_rad_s': self.bandwidth_rad_s,
                 'measurement_noise_std_m_s': self.measurement_noise_std_m_s}
        needed = {'riccati': ('k1_process_weight', 'k1_noise_weight'),
                  'place': ('k1_bandwidth_rad_s',)}[self.k1_method]
        for key, value in knobs.items():
            if (value is not None or key in needed) and not (value is not None and value > 0):
                raise ParameterError(f'parameter uio.{key} must be positive, got {value}')
        if not 0 < self.structure_threshold < 1:
            raise ParameterError('parameter uio.structure_threshold must be in (0, 1)')
        check_band(self.band_hz)
        object.__setattr__(self, 'band_hz', (float(self.band_hz[0]), float(self.band_hz[1])))

    @property
    def k1_options(self) -> dict[str, Any]:
        """Keyword arguments of :func:`design_uio` (add ``sample_time``)."""
        return dict(k1_method=self.k1_method, process_weight=self.process_weight,
                    noise_weight=self.noise_weight, bandwidth_rad_s=self.bandwidth_rad_s)

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> DesignSettings:
        """The ``uio.*`` keys of a flat parameter mapping (``load_parameters()``)."""
        band = get_float_list(params, 'uio.band_hz')
        check_band(band, get_float(params, 'sample_time_s'))
        return cls(kind=get_str(params, 'uio.bank', BANK_KINDS),
                   k1_method=get_str(params, 'uio.k1_method', K1_METHODS),
                   process_weight=get_float(params, 'uio.k1_process_weight'),
                   noise_weight=get_float(params, 'uio.k1_noise_weight'),
                   bandwidth_rad_s=get_float(params, 'uio.k1_bandwidth_rad_s'),
                   structure_threshold=get_float(params, 'uio.structure_threshold'),
                   band_hz=(band[0], band[1]),
                   measurement_noise_std_m_s=get_float(params, 'uio.measurement_noise_std_m_s'))


@dataclass(frozen=True)
class Observer:
    """One observer of the bank: number (from 1), role, inputs it is decoupled from."""

    number: int
    role: str
    decoupled_from: tuple[str, ...]
    design: UIODesign


@dataclass(frozen=True)
class BankDesign:
    """The bank and what it can see.

    ``structure[i, j]``: residual i sensitive to fault ``fault_names[j]``, decided on
    ``peak_gain`` (max over ``band_hz`` of |G_rf(e^{jwTs})|, 2-norm over the residual
    vector, per unit fault) against ``structure_threshold`` times the column maximum.
    ``dc_gain`` is the same at z = 1. ``noise_gain`` is the H2 norm from white sensor
    noise (unit variance on every channel) to the residual: residual RMS =
    ``measurement_noise_std_m_s * noise_gain``. ``usable[i]`` is False for a blind
    observer (sensitive to nothing).
    """

    kind: str
    settings: DesignSettings
    model: DiscreteModel
    observers: tuple[Observer, ...]
    fault_names: tuple[str, ...]
    peak_gain: np.ndarray
    dc_gain: np.ndarray
    noise_gain: np.ndarray
    noise_peak_gain: np.ndarray
    structure: np.ndarray
    usable: np.ndarray

    @property
    def n_observers(self) -> int:
        return len(self.observers)

    @property
    def n_outputs(self) -> int:
        return self.model.n_outputs

    @property
    def n_inputs(self) -> int:
        return self.model.n_inputs

    @property
    def time_constants_s(self) -> np.ndarray:
        return np.array([slowest_time_constant(o.design.generator.A, self.model.sample_time)
                         for o in self.observers])

    def residual_rms(self) -> np.ndarray:
        """Residual RMS (m/s, 2-norm over the vector) from the sensor noise alone."""
        return self.settings.measurement_noise_std_m_s * self.noise_gain

    def detectable_size(self, sigmas: float = 3.0) -> np.ndarray:
        """Smallest fault amplitude (N, m/s or m/s^2; a sinusoid at the worst band
        frequency) whose residual peak reaches ``sigmas`` times the noise RMS; inf where
        insensitive. A fault-to-noise figure in the physical units of each fault."""
        floor = sigmas * self.residual_rms()[:, None]
        with np.errstate(divide='ignore'):
            size = floor / self.peak_gain
        return np.where(self.structure, size, np.inf)

    def fault_to_noise_ratio(self) -> np.ndarray:
        """Varga's J2 restricted to the band: ||G_rf||_inf / ||G_rw||_inf per unit fault."""
        return self.peak_gain / self.noise_peak_gain[:, None]


def _fault_directions(model: DiscreteModel) -> list[tuple[str, np.ndarray | int]]:
    """(name, state direction) for actuator/ground faults, (name, output index) for sensors."""
    directions: list[tuple[str, np.ndarray | int]] = []
    for i in range(model.n_inputs):
        directions.append((f'actuator_{i + 1}', model.B[:, [i]]))
    for j in range(model.n_outputs):
        directions.append((f'sensor_{j + 1}', j))
    directions.append((GROUND_MOTION, model.B_d))
    return directions


def _design_observers(model: DiscreteModel, settings: DesignSettings) -> list[Observer]:
    A, B, B_d, C, Ts = model.A, model.B, model.B_d, model.C, model.sample_time
    m, p = model.n_inputs, model.n_outputs
    robust = settings.kind == 'robust'
    knobs = dict(settings.k1_options, sample_time=Ts)
    ground = (GROUND_MOTION,) if robust else ()
    specs = []
    for i in range(m):
        E1 = np.hstack([B[:, [i]], B_d]) if robust else B[:, [i]]
        specs.append((f'actuator {i + 1}', (f'actuator_{i + 1}',) + ground, (A, B, C, E1)))
    specs.append(('ground motion', (GROUND_MOTION,), (A, B, C, B_d)))
    for j in range(p):
        A_a, B_a, C_a, E_zeta, lift = augment_sensor_fault(A, B, C, j, Ts)
        E1 = np.hstack([lift @ B_d, E_zeta]) if robust else E_zeta
        specs.append((f'sensor {j + 1} (augmented state, eq. 25)', (f'sensor_{j + 1}',) + ground,
                      (A_a, B_a, C_a, E1)))
    if robust:
        specs.append(('detection: no decoupling (sees every fault and the ground motion)',
                      (), (A, B, C, np.zeros((A.shape[0], 0)))))
    else:
        specs.append(("all actuators (the paper's last observer)",
                      tuple(f'actuator_{i + 1}' for i in range(m)), (A, B, C, B)))
    observers = []
    for number, (role, decoupled, matrices) in enumerate(specs, start=1):
        try:
            design = design_uio(*matrices, **knobs)
        except UIODesignError as error:
            raise UIODesignError(f'{settings.kind} bank, observer {number} ({role}): '
                                 f'{error}') from None
        observers.append(Observer(number, role, decoupled, design))
    return observers


def observer_gains(design: UIODesign, model: DiscreteModel, band_hz, sample_time):
    """(peak, dc) gains of one observer from every fault input (order of fault_names)."""
    y_part, _ = design.generator.split(model.n_outputs)
    peaks, dcs = [], []
    p = model.n_outputs
    for _, direction in _fault_directions(model):
        if isinstance(direction, int):
            system = (y_part[0], y_part[1][:, [direction]], y_part[2], y_part[3][:, [direction]])
        else:
            plant = (model.A, direction, model.C, np.zeros((p, 1)))
            system = series(plant, y_part)
        peaks.append(band_peak_gain(system, band_hz, sample_time)[0])
        dcs.append(float(np.linalg.norm(dc_gain(system))))
    return np.array(peaks), np.array(dcs)


def design_bank(discrete_model: DiscreteModel,
                settings: DesignSettings | Mapping[str, Any]) -> BankDesign:
    """Design the bank of ``settings.kind`` for ``discrete_model`` and its structure matrix.

    ``discrete_model`` holds the arrays (``DiscreteModel(A, B, B_d, C, sample_time)``;
    m = B columns dampers, p = C rows sensors, m + p + 2 observers). ``settings`` is a
    :class:`DesignSettings`; a flat parameter mapping is also taken (read by
    ``DesignSettings.from_parameters``) for callers that hold one - new code calls
    :func:`bank_from_parameters`.
    """
    if not isinstance(settings, DesignSettings):
        settings = DesignSettings.from_parameters(settings)
    check_band(settings.band_hz, discrete_model.sample_time)
    if settings.kind == 'both':
        return combine_banks(*(design_bank(discrete_model, replace(settings, kind=kind))
                               for kind in COMBINED_KINDS), settings)
    model = discrete_model
    observers = _design_observers(model, settings)
    Ts = model.sample_time
    peak, dc, noise, noise_peak = [], [], [], []
    for observer in observers:
        observer_peak, observer_dc = observer_gains(observer.design, model, settings.band_hz, Ts)
        peak.append(observer_peak)
        dc.append(observer_dc)
        y_part, _ = observer.design.generator.split(model.n_outputs)
        noise.append(h2_norm(y_part))
        noise_peak.append(float(np.max(band_peak_gain(y_part, settings.band_hz, Ts))))
    peak, dc = np.array(peak), np.array(dc)
    structure = structure_matrix(peak, settings.structure_threshold)
    usable = structure.any(axis=1)
    return BankDesign(kind=settings.kind, settings=settings, model=model,
                      observers=tuple(observers),
                      fault_names=fault_names(model.n_inputs, model.n_outputs),
                      peak_gain=peak, dc_gain=dc, noise_gain=np.array(noise),
                      noise_peak_gain=np.array(noise_peak), structure=structure, usable=usable)


@dataclass(frozen=True)
class CombinedBank(BankDesign):
    """``uio.bank: both``: the robust bank's observers, then the paper bank's, as one bank.

    Every field of :class:`BankDesign` is the two banks' stacked, robust rows first
    (observers 1..n, the paper's n+1..2n, n = m + p + 2, their roles prefixed
    ``paper:``), so the runtime, the nodes, the calibration and the supervisor take it as
    any bank; each bank's structure is decided within its own rows (``structure`` is the
    two matrices stacked). ``banks``: the (robust, paper) designs. ``quiet_only``: the
    rows used while the building is quiet only - the paper rows that see the ground
    motion (all of them but its ground-motion observer, and its blind last one): while
    it shakes their residuals answer the ground motion, and the supervisor gives them no
    threshold (fdi_supervisor.evaluation.threshold), so during shaking the bank isolates
    as the robust bank does and in a quiet building with both.
    """

    banks: tuple[BankDesign, ...]
    quiet_only: np.ndarray


def combine_banks(robust: BankDesign, paper: BankDesign,
                  settings: DesignSettings) -> CombinedBank:
    """The :class:`CombinedBank` of a robust and a paper bank of the same model."""
    if (robust.kind, paper.kind) != COMBINED_KINDS or robust.fault_names != paper.fault_names:
        raise ValueError(f'combine_banks needs a robust and a paper bank of one model, got '
                         f'{robust.kind} and {paper.kind}')
    n = robust.n_observers
    observers = robust.observers + tuple(
        Observer(n + o.number, f'paper: {o.role}', o.decoupled_from, o.design)
        for o in paper.observers)
    ground = paper.structure[:, paper.fault_names.index(GROUND_MOTION)]
    stacked = {name: np.concatenate([getattr(robust, name), getattr(paper, name)])
               for name in ('peak_gain', 'dc_gain', 'noise_gain', 'noise_peak_gain',
                            'structure', 'usable')}
    return CombinedBank(kind=settings.kind, settings=settings, model=robust.model,
                        observers=observers, fault_names=robust.fault_names, **stacked,
                        banks=(robust, paper),
                        quiet_only=np.concatenate([np.zeros(n, bool), ground & paper.usable]))


@dataclass(frozen=True)
class Isolation:
    """Which faults a structure matrix isolates (one fault at a time).

    A fault is isolable when its signature on the usable rows is non-zero and differs
    from every other input's; ``during_ground_motion`` uses only the rows insensitive to
    the ground motion (the others are already active during an earthquake).
    """

    quiet: tuple[str, ...]
    during_ground_motion: tuple[str, ...]


def isolation(bank: BankDesign) -> Isolation:
    names = bank.fault_names
    ground = names.index(GROUND_MOTION)

    def isolable(rows: np.ndarray, candidates) -> tuple[str, ...]:
        signatures = bank.structure[rows]
        found = []
        for j in candidates:
            column = signatures[:, j]
            others = [signatures[:, k] for k in range(len(names)) if k != j]
            if column.any() and not any(np.array_equal(column, o) for o in others):
                found.append(names[j])
        return tuple(found)

    quiet = isolable(bank.usable, range(len(names)))
    rows = bank.usable & ~bank.structure[:, ground]
    faults = [j for j in range(len(names)) if j != ground]
    return Isolation(quiet=quiet, during_ground_motion=isolable(rows, faults))


def bank_from_parameters(params: Mapping[str, Any]) -> BankDesign:
    """The bank of a flat parameter mapping: the nominal model of the file, designed with
    its ``uio.*`` settings (the one adapter from the parameter file to :func:`design_bank`;
    the bank node, the supervisor and the offline chain all call it)."""
    _, discrete_model = load_model(params)
    return design_bank(discrete_model, params)
