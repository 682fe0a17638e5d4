"""Lost samples: the bank bridges a gap (uio_bank.runtime.ResidualBank.bridge), the batch
path bridges it the same way (fill_gaps), and the supervisor warms up for gap_warmup_s
after a gap too long to evaluate across. Stepping across a gap instead named components in
a fault-free building (docs/supervisor.md "Lost samples"); these tests show that on a
simulated El Centro record and that the fix keeps the diagnoses of real faults."""

import dataclasses

import numpy as np
import pytest

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from fdi_supervisor.supervisor import supervise
from fdi_supervisor.uncertainty import UncertaintyEvaluator
from sil_common.arrays import gap_inputs
from sil_common.parameters import load_parameters
from uio_bank.extended import ExtendedResiduals
from uio_bank.runtime import ResidualBank, fill_gaps, run_bank

TS_NS = 1_000_000
STRONG_MOTION = 12_000       # samples: the first 12 s of El Centro, its strong motion


@pytest.fixture(scope='module')
def params():
    return load_parameters()


@pytest.fixture(scope='module')
def robust(params):
    return closed_loop.design(params)


@pytest.fixture(scope='module')
def elcentro(params, robust):
    """40 s El Centro at 1 m/s^2, no fault: the run the supervisor must stay quiet on."""
    return closed_loop.run(params, robust, load_scenario('elcentro'))


def gappy(n: int, length: tuple[int, int], every: int, seed: int) -> np.ndarray:
    """Kept samples (bool, n): gaps of ``length`` (lo, hi) samples about every ``every``,
    from 0.6 s on (after the start's warm-up)."""
    rng = np.random.default_rng(seed)
    keep = np.ones(n, bool)
    k = 600
    while k < n - 50:
        g = int(rng.integers(length[0], length[1] + 1))
        keep[k:k + g] = False
        k += g + int(rng.integers(every // 2, every * 3 // 2))
    return keep


def fdi_messages(diagnosis) -> set[str]:
    return {s.message.split(' (')[0].split(':')[0] for _, statuses in diagnosis.changes
            for s in statuses if s.name == 'fdi'}


def isolated(diagnosis) -> set[str]:
    return {s.message.split(': ', 1)[1].split(' (')[0] for _, statuses in diagnosis.changes
            for s in statuses if s.name == 'fdi' and s.message.startswith('fault isolated')}


def test_gap_inputs_are_the_straight_line_between_the_samples_around_the_gap():
    before, after = np.array([1.0, -2.0, 0.5]), np.array([4.0, 2.0, 0.5])
    for missing in (1, 2, 7):
        expected = np.linspace(before, after, missing + 2)[1:-1]
        np.testing.assert_allclose(gap_inputs(before, after, missing), expected, rtol=1e-15)


def test_bridging_a_ramp_is_stepping_through_it(robust):
    """Inputs on a straight line: the bridged state is the stepped one (to rounding)."""
    rng = np.random.default_rng(1)
    y0, y1 = rng.normal(size=3) * 1e-2, rng.normal(size=3) * 1e-2
    u0, u1 = rng.normal(size=3) * 1e3, rng.normal(size=3) * 1e3
    stepped, bridged = ResidualBank(robust), ResidualBank(robust)
    for _ in range(20):                      # a common history first
        w = rng.normal(size=3) * 1e-2, rng.normal(size=3) * 1e3
        stepped.step(*w)
        bridged.step(*w)
    missing = 9
    for a in np.arange(missing + 2) / (missing + 1):
        last_stepped = stepped.step_flat(y0 + a * (y1 - y0), u0 + a * (u1 - u0))
    bridged.step_flat(y0, u0)
    bridged.bridge((y0, u0), (y1, u1), missing)
    last_bridged = bridged.step_flat(y1, u1)
    np.testing.assert_allclose(last_bridged, last_stepped, rtol=1e-12,
                               atol=1e-12 * np.abs(last_stepped).max())


def test_the_nodes_bridging_equals_the_batch_path_sample_by_sample(robust, elcentro):
    """ResidualBank.bridge + step (what the node runs) against fill_gaps + run_bank (the
    lfilter path of the bag analysis)."""
    sim = elcentro.simulation
    n = 6000
    keep = gappy(n, (1, 40), 150, seed=2)
    y, u = sim.measurement[:n][keep], sim.command[:n][keep]
    time_ns = np.flatnonzero(keep) * TS_NS
    bank, stepped, last = ResidualBank(robust), [], None
    for k, t in enumerate(time_ns):
        if last is not None and t - time_ns[last] > TS_NS:
            bank.bridge((y[last], u[last]), (y[k], u[k]), (t - time_ns[last]) // TS_NS - 1)
        stepped.append(bank.step_flat(y[k], u[k]))
        last = k
    rows, (y_full, u_full) = fill_gaps(time_ns, TS_NS, y, u)
    assert len(y_full) == np.flatnonzero(keep)[-1] + 1
    batch = np.stack(run_bank(robust, y_full, u_full), axis=1)[rows]
    stepped = np.array(stepped).reshape(batch.shape)
    assert np.max(np.abs(stepped - batch)) <= 1e-9 * np.abs(batch).max()


def test_mr_bridging_equals_the_batch_path(params):
    """The MR monitor (bank on the load cells + damper models): ExtendedResiduals.bridge
    against closed_loop.monitor_residuals with the stamps."""
    mr = dict(params, **{'building.actuator': 'mr', 'controller.kind': 'clipped_optimal'})
    design = closed_loop.design(mr)
    sim = closed_loop.simulate(mr, load_scenario('elcentro').replace(duration_s=3.0))
    keep = gappy(3000, (1, 30), 200, seed=3)
    y, f, v = (a[keep] for a in (sim.measurement, sim.measured_force, sim.command))
    time_ns = np.flatnonzero(keep) * TS_NS
    monitor, stepped = ExtendedResiduals(design), []
    for k in range(len(time_ns)):
        if k and time_ns[k] - time_ns[k - 1] > TS_NS:
            monitor.bridge((y[k - 1], f[k - 1], v[k - 1]), (y[k], f[k], v[k]),
                           (time_ns[k] - time_ns[k - 1]) // TS_NS - 1)
        stepped.append(monitor.step(y[k], f[k], v[k]))
    batch = closed_loop.monitor_residuals(design, y, f, f, v, time_ns, TS_NS)
    stepped = np.array(stepped)
    assert stepped.shape == batch.shape
    for o in range(batch.shape[1]):
        scale = max(np.abs(batch[:, o]).max(), 1e-300)
        assert np.max(np.abs(stepped[:, o] - batch[:, o])) <= 1e-9 * scale, o + 1


def test_short_gaps_stepped_across_name_a_component_bridged_they_do_not(params, robust,
                                                                        elcentro):
    """Gaps of 1-3 samples about every 0.2 s, the first 12 s of a fault-free El Centro run:
    the supervisor evaluates across them (max_gap_samples 10)."""
    sim, time_ns = elcentro.simulation, elcentro.time_ns
    keep = gappy(len(time_ns), (1, 3), 200, seed=1)
    keep[STRONG_MOTION:] = False
    y, u, t = sim.measurement[keep], sim.command[keep], time_ns[keep]
    config = closed_loop.supervisor_config(params, robust)
    across = np.stack(run_bank(robust, y, u), axis=1)      # the bank before this fix
    assert isolated(supervise(config, t, across, y, u)), 'stepping across no longer fails'
    bridged = closed_loop.monitor_residuals(robust, y, u, u, u, t, TS_NS)
    diagnosis = supervise(config, t, bridged, y, u)
    assert fdi_messages(diagnosis) == {'warming up', 'no fault'}
    # the bridged residuals stay at the sensor noise (1e-4 m/s) of the full-rate ones
    assert np.max(np.abs(bridged - elcentro.residuals[keep])) < 3e-4


def test_after_a_long_gap_the_supervisor_waits_gap_warmup_s(params, robust, elcentro):
    """Gaps of 200 samples every ~2.7 s over the first 12 s of El Centro: a 0.5 s warm-up
    after each still saw an alarm in the fault-free building; the default gap_warmup_s
    (3 s) does not."""
    sim, time_ns = elcentro.simulation, elcentro.time_ns
    keep = gappy(len(time_ns), (200, 200), 2700, seed=4)
    keep[STRONG_MOTION:] = False
    y, u, t = sim.measurement[keep], sim.command[keep], time_ns[keep]
    residuals = closed_loop.monitor_residuals(robust, y, u, u, u, t, TS_NS)
    config = closed_loop.supervisor_config(params, robust)
    assert config.gap_warmup_samples == 3000 and config.warmup_samples == 500
    assert fdi_messages(supervise(config, t, residuals, y, u)) == {'warming up', 'no fault'}
    short = dataclasses.replace(config, gap_warmup_samples=config.warmup_samples)
    assert 'fault detected, not isolated' in fdi_messages(supervise(short, t, residuals, y, u))


def test_the_warmup_after_a_gap_lasts_gap_warmup_samples(params, robust, elcentro):
    """STALE for warmup_samples after the start, for gap_warmup_samples accepted samples
    after a gap longer than max_gap_samples, none after a shorter one."""
    sim, time_ns = elcentro.simulation, elcentro.time_ns
    n = 8000
    keep = np.ones(n, bool)
    keep[1000:1005] = False          # 5 missing: evaluated across
    keep[3000:3050] = False          # 50 missing: a reset
    y, u, t = sim.measurement[:n][keep], sim.command[:n][keep], time_ns[:n][keep]
    residuals = closed_loop.monitor_residuals(robust, y, u, u, u, t, TS_NS)
    config = dataclasses.replace(closed_loop.supervisor_config(params, robust),
                                 warmup_samples=300, gap_warmup_samples=1200)
    diagnosis = supervise(config, t, residuals, y, u)
    flips, warming = [], False        # (sample, into warm-up?) at each change of it
    for k, statuses in diagnosis.changes:
        now = [s for s in statuses if s.name == 'fdi'][0].message.startswith('warming up')
        if now != warming or not flips:
            flips.append((int(t[k]) // TS_NS, now))
        warming = now
    assert flips == [(0, True), (300, False),          # the start: 300 samples
                     (3050, True),                     # the sample after the long gap
                     (3050 + 1200, False)]             # 1200 accepted samples later


@pytest.mark.parametrize('name', ['elcentro_sensor_fault', 'elcentro_actuator_fault'])
def test_faults_are_still_named_with_lost_samples(params, robust, name):
    """The same component is isolated with 1-10 sample gaps (~8 % lost) as without."""
    scenario = load_scenario(name)
    scenario = scenario.replace(duration_s=scenario.faults[0].start_s + 4.0)
    run = closed_loop.run(params, robust, scenario)
    sim, time_ns = run.simulation, run.time_ns
    config = closed_loop.supervisor_config(params, robust)
    complete = isolated(supervise(config, time_ns, run.residuals, sim.measurement,
                                  sim.command))
    assert complete == {scenario.faults[0].component}
    keep = gappy(len(time_ns), (1, 10), 70, seed=5)
    y, u, t = sim.measurement[keep], sim.command[keep], time_ns[keep]
    residuals = closed_loop.monitor_residuals(robust, y, u, u, u, t, TS_NS)
    assert isolated(supervise(config, t, residuals, y, u)) == complete


def test_the_uncertainty_filter_is_bridged_over_a_gap(params, robust, elcentro):
    """The tracked correction's filter (driven by y) over 50 lost samples in the strong
    motion: bridged on the straight line of y it stays within 2 % of the filter that saw
    every sample; restarted at rest (what a restart did before) it is off by its whole
    state."""
    config = closed_loop.supervisor_config(params, robust)
    assert config.uncertainty is not None         # the default: tracking on
    y = elcentro.simulation.measurement
    complete, bridged, restarted = (UncertaintyEvaluator(config.uncertainty)
                                    for _ in range(3))
    start, missing = 2500, 50
    for k in range(start):
        for evaluator in (complete, bridged, restarted):
            evaluator.step(y[k])
    for k in range(start, start + missing):
        complete.step(y[k])
    bridged.bridge(y[start - 1], y[start + missing], missing)
    restarted.reset()

    def error(evaluator):
        return (np.linalg.norm(evaluator._state - complete._state)
                / np.linalg.norm(complete._state))

    assert error(bridged) < 0.02
    assert error(restarted) == 1.0


def test_a_jump_beyond_the_stamp_guard_starts_a_new_timeline(robust, elcentro):
    """A record whose second part comes an hour later (two runs in one bag): the batch
    path bridges nothing across it (no hour of filled samples); after the jump the
    residuals are those of the second part run from the zero state, as the node's pairer
    resets its observers on a new timeline."""
    sim = elcentro.simulation
    first, second = np.arange(0, 1500), np.arange(3000, 4500)
    time_ns = np.concatenate([first * TS_NS, 3600_000_000_000 + second * TS_NS])
    y = np.concatenate([sim.measurement[first], sim.measurement[second]])
    u = np.concatenate([sim.command[first], sim.command[second]])
    residuals = closed_loop.monitor_residuals(robust, y, u, u, u, time_ns, TS_NS)
    assert residuals.shape == (3000, robust.n_observers, 3)
    fresh = np.stack(run_bank(robust, y[1500:], u[1500:]), axis=1)
    np.testing.assert_array_equal(residuals[1500:], fresh)
    np.testing.assert_array_equal(residuals[:1500], elcentro.residuals[:1500])
