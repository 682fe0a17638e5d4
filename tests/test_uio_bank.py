"""The bank against simulation: decoupling to numerical zero, reaction to every other input,
and the computed structure matrix (transfer-function gains) equal to what simulations show.

Open loop: the plant of sil_common.model stepped here with a random known command.
Closed loop: building_sim.simulation.simulate with the LQR controller (no sensor noise).
"""

import numpy as np
import pytest

from building_sim.faults import Fault
from building_sim.scenario import SensorNoise, load_scenario
from fdi_evaluation.closed_loop import simulate
from sil_common.model import load_model
from sil_common.parameters import load_parameters
from uio_bank.bank import GROUND_MOTION, design_bank, isolation
from uio_bank.runtime import run_bank

DECOUPLED_TOL = 1e-9     # the bound, relative to the fault's effect elsewhere
SENSITIVE_TOL = 1e-6     # the design's structure threshold (uio.structure_threshold)


@pytest.fixture(scope='module')
def params():
    return load_parameters()


@pytest.fixture(scope='module')
def banks(params):
    model = load_model(params)[1]
    return {kind: design_bank(model, dict(params, **{'uio.bank': kind}))
            for kind in ('paper', 'robust')}


def open_loop_record(model, fault: str, n_samples: int = 4000, seed: int = 0):
    """(y, u) of the plant with a random command and one random fault input."""
    rng = np.random.default_rng(seed)
    A, B, B_d, C = model.A, model.B, model.B_d, model.C
    u = 2e4 * rng.standard_normal((n_samples, B.shape[1]))
    signal = rng.standard_normal(n_samples) + (np.arange(n_samples) > n_samples // 4)
    x = np.zeros(A.shape[0])
    y = np.empty((n_samples, C.shape[0]))
    for k in range(n_samples):
        y[k] = C @ x
        force = u[k].copy()
        if fault.startswith('actuator'):
            force[int(fault.split('_')[1]) - 1] += 5e4 * signal[k]
        if fault.startswith('sensor'):
            y[k, int(fault.split('_')[1]) - 1] += 1e-2 * signal[k]
        ground = signal[k] if fault == GROUND_MOTION else 0.0
        x = A @ x + B @ force + B_d.ravel() * ground
    return y, u


def closed_loop_record(params, fault: str):
    quiet = load_scenario('fault_free').replace(duration_s=3.0,
                                                sensor_noise=SensorNoise(std_m_s=0.0))
    if fault == GROUND_MOTION:
        scenario = load_scenario('elcentro').replace(duration_s=3.0,
                                                     sensor_noise=SensorNoise(std_m_s=0.0))
    elif fault.startswith('actuator'):
        scenario = quiet.replace(faults=(Fault(fault, 'additive', 0.5, 5e4),))
    else:   # a square-wave bias: broad-band, so weak channels show too
        scenario = quiet.replace(faults=(Fault(fault, 'intermittent', 0.5, 1e-2,
                                               period_s=0.2, duty=0.5),))
    record = simulate(params, scenario)
    return record.measurement, record.command


def check_against_structure(bank, fault: str, residuals: list[np.ndarray]):
    j = bank.fault_names.index(fault)
    size = np.array([np.max(np.abs(r)) for r in residuals])
    for i, observer in enumerate(bank.observers):
        others = np.max(np.delete(size, i))
        assert others > 0
        if bank.structure[i, j]:
            assert size[i] > SENSITIVE_TOL * others, (observer.number, fault, size)
        else:
            # rounding grows with the conditioning of the decoupling (||H|| ~ 1/sigma_min)
            conditioning = 1.0 / observer.design.rank.smallest_singular_value
            assert size[i] < DECOUPLED_TOL * conditioning * others, (observer.number, fault,
                                                                      size)


@pytest.mark.parametrize('kind', ['paper', 'robust'])
@pytest.mark.parametrize('fault', ['actuator_1', 'actuator_2', 'actuator_3', 'sensor_1',
                                   'sensor_2', 'sensor_3', GROUND_MOTION])
def test_structure_matches_open_loop_simulation(banks, kind, fault):
    bank = banks[kind]
    y, u = open_loop_record(bank.model, fault)
    check_against_structure(bank, fault, run_bank(bank, y, u))


@pytest.fixture(scope='module')
def closed_loop(params):
    faults = ['actuator_1', 'actuator_2', 'actuator_3', 'sensor_1', 'sensor_2', 'sensor_3',
              GROUND_MOTION]
    return {fault: closed_loop_record(params, fault) for fault in faults}


@pytest.mark.parametrize('kind', ['paper', 'robust'])
@pytest.mark.parametrize('fault', ['actuator_1', 'actuator_2', 'actuator_3', 'sensor_1',
                                   'sensor_2', 'sensor_3', GROUND_MOTION])
def test_structure_matches_closed_loop_simulation(banks, closed_loop, kind, fault):
    y, u = closed_loop[fault]
    check_against_structure(banks[kind], fault, run_bank(banks[kind], y, u))


def test_known_command_is_decoupled(banks):
    """Without any fault the residual of a plant driven by 2e4 N commands is zero."""
    bank = banks['robust']
    rng = np.random.default_rng(7)
    A, B, C = bank.model.A, bank.model.B, bank.model.C
    u = 2e4 * rng.standard_normal((3000, 3))
    x, y = np.zeros(6), np.empty((3000, 3))
    for k in range(3000):
        y[k] = C @ x
        x = A @ x + B @ u[k]
    residual = np.max([np.max(np.abs(r)) for r in run_bank(bank, y, u)])
    assert residual < 1e-9 * np.max(np.abs(y))


def test_paper_observer_8_blind_and_unusable(banks):
    paper = banks['paper']
    assert paper.fault_names == ('actuator_1', 'actuator_2', 'actuator_3', 'sensor_1',
                                 'sensor_2', 'sensor_3', GROUND_MOTION)
    assert paper.structure.shape == (8, 7)
    assert list(paper.usable) == [True] * 7 + [False]
    assert not paper.structure[7].any()
    y, u = open_loop_record(paper.model, 'sensor_1')
    assert np.max(np.abs(run_bank(paper, y, u)[7])) < 1e-12


def test_expected_structure_pattern(banks):
    """Each observer is insensitive exactly to what it was decoupled from."""
    for bank in banks.values():
        for i, observer in enumerate(bank.observers):
            if not bank.usable[i]:
                continue
            insensitive = {bank.fault_names[j] for j in np.flatnonzero(~bank.structure[i])}
            assert insensitive == set(observer.decoupled_from), observer.number


def test_robust_bank_isolates_more(banks):
    """Why 'robust' is the default: the paper bank isolates nothing during an earthquake."""
    paper, robust = isolation(banks['paper']), isolation(banks['robust'])
    assert paper.during_ground_motion == ()
    assert set(robust.during_ground_motion) == {'actuator_1', 'actuator_2', 'actuator_3',
                                                'sensor_1', 'sensor_2', 'sensor_3'}
    assert len(robust.quiet) == len(paper.quiet) == 7
