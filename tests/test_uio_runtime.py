"""Runtime: the per-sample bank and the batch agree sample by sample; bad input is refused
(stamp pairing: tests/test_pairing.py)."""

import numpy as np
import pytest
from building_variants import FIVE_STORY, TWO_STORY

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation.closed_loop import simulate
from sil_common.model import load_model
from sil_common.parameters import load_parameters
from uio_bank.bank import bank_from_parameters, design_bank
from uio_bank.runtime import ResidualBank, run_bank


@pytest.fixture(scope='module', params=['paper', 'robust'])
def bank(request):
    params = load_parameters()
    return design_bank(load_model(params)[1], dict(params, **{'uio.bank': request.param}))


@pytest.fixture(scope='module')
def record():
    """Closed loop, El Centro, sensor noise and a damper fault: everything excited."""
    scenario = load_scenario('elcentro').replace(
        duration_s=4.0, faults=(Fault('actuator_2', 'additive', 2.0, 5e4),))
    return simulate(load_parameters(), scenario)


def stepped(bank, measurement, command, observers=None):
    runner = ResidualBank(bank, observers)
    return np.array([runner.step(y, u) for y, u in zip(measurement, command, strict=True)])


def test_step_equals_batch_sample_by_sample(bank, record):
    batch = run_bank(bank, record.measurement, record.command)
    steps = stepped(bank, record.measurement, record.command)
    assert steps.shape == (record.measurement.shape[0], bank.n_observers, bank.n_outputs)
    for i in range(bank.n_observers):
        scale = max(np.max(np.abs(batch[i])), 1e-300)
        assert np.max(np.abs(steps[:, i] - batch[i])) <= 1e-10 * scale, i + 1


def test_batch_equals_plain_state_space_loop(bank, record):
    """Second code path: each generator stepped with its own (A, B, C, D)."""
    w = np.hstack([record.measurement, record.command])[:2000]
    batch = run_bank(bank, record.measurement[:2000], record.command[:2000])
    for observer, residual in zip(bank.observers, batch, strict=True):
        g = observer.design.generator
        xi = np.zeros(g.order)
        expected = np.empty((w.shape[0], bank.n_outputs))
        for k, wk in enumerate(w):
            expected[k] = g.C @ xi + g.D @ wk
            xi = g.A @ xi + g.B @ wk
        assert np.allclose(residual, expected, rtol=0,
                           atol=1e-10 * max(np.abs(expected).max(), 1e-300))


def test_selected_observers_and_reset(bank, record):
    y, u = record.measurement[:500], record.command[:500]
    every = stepped(bank, y, u)
    some = stepped(bank, y, u, observers=(5, 2))
    scale = np.abs(every).max()   # a smaller block-diagonal sums in another order
    assert np.allclose(some[:, 0], every[:, 4], rtol=0, atol=1e-12 * scale)
    assert np.allclose(some[:, 1], every[:, 1], rtol=0, atol=1e-12 * scale)
    runner = ResidualBank(bank)
    for yk, uk in zip(y, u, strict=True):
        runner.step(yk, uk)
    runner.reset()
    again = np.array([runner.step(yk, uk) for yk, uk in zip(y, u, strict=True)])
    assert np.array_equal(again, every)


def test_bad_input_is_refused_with_a_message(bank):
    runner = ResidualBank(bank)
    with pytest.raises(ValueError, match='non-finite'):
        runner.step([np.nan, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='y of length 3'):
        runner.step([0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r'measurement must be \(N, 3\)'):
        run_bank(bank, np.zeros((10, 2)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match=r'command must be \(10, 3\)'):
        run_bank(bank, np.zeros((10, 3)), np.zeros((9, 3)))
    with pytest.raises(ValueError, match='NaN or inf'):
        run_bank(bank, np.full((10, 3), np.inf), np.zeros((10, 3)))
    with pytest.raises(ValueError, match='observer 9 is not in 1..8'):
        ResidualBank(bank, (9,))


def test_long_run_stays_bounded(bank):
    """Poles strictly inside: 200 s of random data does not drift (no z = 1 mode runs)."""
    rng = np.random.default_rng(3)
    n = 200_000
    residual = run_bank(bank, 1e-2 * rng.standard_normal((n, 3)),
                        1e4 * rng.standard_normal((n, 3)))
    for r in residual:
        first, last = np.abs(r[: n // 10]).max(), np.abs(r[-n // 10:]).max()
        assert last <= 2 * first + 1e-300


@pytest.mark.parametrize('building, overrides, kind', [('two_story', TWO_STORY, 'paper'),
                                                       ('five_story', FIVE_STORY, 'robust')],
                         ids=['two_story-paper', 'five_story-robust'])
def test_other_buildings_step_equals_batch(building, overrides, kind):
    """A 2-story 2-damper and a 5-story 3-damper building in closed loop (El Centro, sensor
    noise, a damper fault): m + p + 2 residuals of length p, step = batch sample by sample,
    sizes in the error messages from the model."""
    params = load_parameters(overrides=dict(overrides, **{'uio.bank': kind}))
    bank = bank_from_parameters(params)
    m, p = bank.n_inputs, bank.n_outputs
    record = simulate(params, load_scenario('elcentro').replace(
        duration_s=2.0, faults=(Fault('actuator_2', 'additive', 1.0, 5e4),)))
    assert record.measurement.shape[1] == p and record.command.shape[1] == m
    batch = run_bank(bank, record.measurement, record.command)
    steps = stepped(bank, record.measurement, record.command)
    assert steps.shape == (record.measurement.shape[0], m + p + 2, p)
    for i in range(bank.n_observers):
        scale = max(np.max(np.abs(batch[i])), 1e-300)
        assert np.max(np.abs(steps[:, i] - batch[i])) <= 1e-10 * scale, (building, i + 1)
    with pytest.raises(ValueError, match=f'y of length {p} and u of length {m}'):
        ResidualBank(bank).step(np.zeros(p + 1), np.zeros(m))
    with pytest.raises(ValueError, match=rf'command must be \(10, {m}\)'):
        run_bank(bank, np.zeros((10, p)), np.zeros((10, m + 1)))


def test_step_flat_is_every_observer_in_one_row(bank, record):
    """step_flat (the one-node bank's /uio/residuals row) against each generator stepped
    with its own (A, B, C, D), observer after observer; a bad sample is refused."""
    w = np.hstack([record.measurement, record.command])[:1000]
    p = bank.n_outputs
    runner = ResidualBank(bank)
    states = [np.zeros(o.design.generator.order) for o in bank.observers]
    for wk in w:
        row = runner.step_flat(wk[:p], wk[p:])
        expected = []
        for i, observer in enumerate(bank.observers):
            g = observer.design.generator
            expected.append(g.C @ states[i] + g.D @ wk)
            states[i] = g.A @ states[i] + g.B @ wk
        expected = np.concatenate(expected)
        assert row.shape == (bank.n_observers * p,)
        assert np.allclose(row, expected, rtol=0,
                           atol=1e-10 * max(np.abs(expected).max(), 1e-300))
    with pytest.raises(ValueError, match='non-finite'):
        runner.step_flat(np.full(p, np.nan), w[0, p:])
    with pytest.raises(ValueError, match='length'):
        runner.step_flat(w[0, :p - 1], w[0, p:])
