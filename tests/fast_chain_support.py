"""What the two comparisons of the compiled offline chain share (tests/test_fast_chain.py,
tests/test_fast_supervisor.py): the chains, the sample-by-sample
comparison against the Python chain (closed_loop.run + closed_loop.diagnose, the cores the
nodes call), synthetic supervisor records.

Two files rather than one so that pytest-xdist (--dist loadfile) runs them on two workers:
as one file it was the suite's longest (~100 s on one worker under load).
Numba compiles once per test process (the kernels are cached on disk, so later runs only
load them).
"""

import dataclasses

import numpy as np
import pytest

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop, fast_chain
from sil_common.parameters import load_parameters

RTOL = 1e-9     # of each stream's largest absolute value over the record


def compiled_chain(params: dict, bank: str | None = None) -> fast_chain.FastChain:
    """The compiled chain of ``params`` (its own ``uio.bank`` unless ``bank`` is given)."""
    if bank is not None:
        params = dict(params, **{'uio.bank': bank})
    return fast_chain.FastChain(params, closed_loop.design(params))


def chain_fixture(bank: str | None = None):
    """A module fixture of the shipped parameters' compiled chain (``bank``: as above);
    each test file holds its own: ``robust = chain_fixture()``."""
    return pytest.fixture(scope='module')(lambda: compiled_chain(load_parameters(), bank))


parameters_fixture = pytest.fixture(scope='module')(load_parameters)


def assert_close(fast, reference, what):
    fast, reference = np.asarray(fast), np.asarray(reference)
    assert fast.shape == reference.shape, what
    # +inf: a threshold that does not apply (uio.bank: both, shaking) - at the same samples
    infinite = np.isinf(reference)
    assert np.array_equal(np.isinf(fast), infinite), f'{what}: not infinite at the same samples'
    fast, reference = fast[~infinite], reference[~infinite]
    scale = np.abs(reference).max(initial=0.0)
    error = np.abs(fast - reference).max(initial=0.0)
    assert error <= RTOL * scale, f'{what}: error {error:.3g} against scale {scale:.3g}'


def assert_same_diagnosis(fast, reference):
    """Every change of decision at the same sample, with the same statuses (levels,
    messages, isolated component, onset), and the same alarms."""
    assert [k for k, _ in fast.changes] == [k for k, _ in reference.changes]
    for (k, statuses), (_, expected) in zip(fast.changes, reference.changes, strict=True):
        assert statuses == expected, f'decision at sample {k}'
    assert fast.status_names == reference.status_names
    assert np.array_equal(fast.levels, reference.levels)
    assert np.array_equal(fast.alarms, reference.alarms)
    assert np.array_equal(fast.time_ns, reference.time_ns)


def compare_runs(chain, scenario, python_run=None):
    """The compiled chain's run of ``scenario`` against the Python chain's, sample by
    sample; ``python_run``: the Python chain's (run, diagnosis) if already computed (for
    the same parameters). Returns the Python chain's diagnosis."""
    if python_run is None:
        run = closed_loop.run(chain.params, chain.bank, scenario)
        python_run = run, closed_loop.diagnose(chain.params, chain.bank, run)
    reference, diagnosis = python_run
    simulation, residuals, fast_diagnosis = chain.run(scenario)
    expected = reference.simulation
    assert np.array_equal(simulation.time_s, expected.time_s)
    assert np.array_equal(simulation.ground_acceleration, expected.ground_acceleration)
    assert sorted(simulation.fault_active) == sorted(expected.fault_active)
    for name, active in expected.fault_active.items():
        assert np.array_equal(simulation.fault_active[name], active), name
    for name in ('measurement', 'command', 'applied_force', 'state'):
        assert_close(getattr(simulation, name), getattr(expected, name), name)
    assert residuals.shape == reference.residuals.shape
    for i in range(residuals.shape[1]):      # each observer on its own scale
        assert_close(residuals[:, i], reference.residuals[:, i], f'residual {i + 1}')
    assert_close(fast_diagnosis.evaluation, diagnosis.evaluation, 'J')
    assert_close(fast_diagnosis.threshold, diagnosis.threshold, 'Th')
    assert_same_diagnosis(fast_diagnosis, diagnosis)
    return diagnosis


def weak_elcentro(peak_m_s2: float, fault: Fault, duration_s: float = 5.0):
    base = load_scenario('elcentro')
    return base.replace(duration_s=duration_s, faults=(fault,), ground_motion=dataclasses.replace(
        base.ground_motion, peak_m_s2=peak_m_s2))


def synthetic_record(rng, config, n=5000):
    """Residual noise of the calibrated covariance (from the whitening: r = W_i^+ z) with
    bursts on random observer subsets (episodes, isolations, timeouts) and stretches of
    large response (shaking on and off)."""
    residuals = np.zeros((n, config.evaluation.n_observers, 3))
    for i, whitening in enumerate(config.evaluation.whitening):
        residuals[:, i] = rng.standard_normal((n, whitening.shape[0])) @ np.linalg.pinv(
            whitening).T
    for _ in range(rng.integers(0, 25)):
        start = rng.integers(0, n - 10)
        observers = rng.random(residuals.shape[1]) < 0.4
        residuals[start:start + rng.integers(1, 400), observers] *= rng.uniform(1, 4)
    measurement = 1e-4 * rng.standard_normal((n, 3))
    for _ in range(rng.integers(0, 4)):
        start = rng.integers(0, n - 10)
        measurement[start:start + rng.integers(1, 2000)] *= rng.uniform(1, 300)
    command = rng.standard_normal((n, 3)) * rng.choice([1e-3, 1e-2, 0.05])
    return np.arange(n, dtype=np.int64) * 1_000_000, residuals, measurement, command
