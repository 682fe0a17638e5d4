"""The bank against simulation: decoupling to numerical zero, reaction to every other input,
and the computed structure matrix (transfer-function gains) equal to what simulations show.

Open loop: the plant of sil_common.model stepped here with a random known command.
Closed loop: building_sim.simulation.simulate with the LQR controller (no sensor noise).
Buildings: the paper's (shipped file) and, by overriding ``building.*`` keys, a 2-story
2-damper and a 5-story 3-damper one (tests/building_variants.py): the bank size, the
fault names and the structure matrix follow from the model.
"""

from dataclasses import replace

import numpy as np
import pytest
from building_variants import FIVE_STORY, TWO_STORY, shear_frame
from scipy.linalg import eigvals
from scipy.signal import dlsim

from building_sim.faults import Fault
from building_sim.scenario import SensorNoise, load_scenario
from fdi_evaluation.closed_loop import simulate
from sil_common.contract import n_observers
from sil_common.model import DiscreteModel, load_model
from sil_common.parameters import ParameterError, load_parameters
from uio_bank.bank import (
    GROUND_MOTION,
    DesignSettings,
    bank_from_parameters,
    design_bank,
    fault_names,
    isolation,
)
from uio_bank.design import UIODesignError, augment_sensor_fault
from uio_bank.runtime import ResidualBank, run_bank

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


def check_against_structure(bank, fault: str, residuals: list[np.ndarray],
                            leaking: tuple[int, ...] = ()):
    """``leaking``: observer numbers whose decoupling is a known defect (KNOWN_LEAKS),
    checked there instead."""
    j = bank.fault_names.index(fault)
    size = np.array([np.max(np.abs(r)) for r in residuals])
    for i, observer in enumerate(bank.observers):
        others = np.max(np.delete(size, i))
        assert others > 0
        if observer.number in leaking and not bank.structure[i, j]:
            continue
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


# --- other buildings: the bank follows from the model ----------------------------------

BUILDINGS = {'paper': {}, 'two_story': TWO_STORY, 'five_story': FIVE_STORY}
# (building, bank kind) pairs that exist; the 2-story robust bank does not (see
# test_two_story_robust_bank_does_not_exist_and_says_why)
DESIGNS = [('paper', 'paper'), ('paper', 'robust'), ('two_story', 'paper'),
           ('five_story', 'paper'), ('five_story', 'robust')]
# Measured, not yet fixed: on the 5-story building the robust sensor observers (decoupled
# from sensor j and the ground) leak their unknown inputs at 3e-10..1.4e-9 (observer 5,
# sigma_min(C E1) = 4e-4: 1.1e-5) of the inputs' effect on y. The observable-part
# projection of design_uio needs span(V_u) T A-invariant; its staircase basis is so only
# to 2e-11..6e-10 of ||T A - I|| there (paper building: <= 3e-15), and the dropped
# coupling V_o^T F V_u feeds the z = 1 integrator of the unobservable part into r.
# Bounds a little above the measured leaks (regressions fail); the strict xfail below
# turns red when a fix reaches 1e-9. Observer 5 also leaks a sensor-1 step at 7e-5 of the
# other rows (its z = 1 drift lies below the 0.1 Hz band of the structure matrix).
KNOWN_LEAKS = {('five_story', 'robust'): {5: 1e-4, 6: 1e-8, 7: 1e-8, 8: 1e-8, 9: 1e-8}}
# observer 5's leak of the ground motion is 4.5e-4 of the largest band gain: above the
# structure threshold (1e-6), so the structure matrix shows it sensitive to the ground
LEAK_SHOWN_AS_SENSITIVE = {('five_story', 'robust'): {5: {GROUND_MOTION}}}


@pytest.fixture(scope='module')
def building_banks(params):
    return {(building, kind): bank_from_parameters(
        dict(params, **BUILDINGS[building], **{'uio.bank': kind}))
        for building, kind in DESIGNS}


def test_building_variants_use_the_file_conventions(params):
    """shear_frame with the paper's stories reproduces the shipped K and L_u."""
    paper = shear_frame([1.6e6, 1.8e6, 1.6e6], [6e3] * 3, damper_stories=[1, 2, 3])
    for key in ('building.stiffness_N_per_m', 'building.damper_location',
                'building.story_mass_kg'):
        assert np.allclose(paper[key], params[key], rtol=1e-12, atol=0), key
    building, _ = load_model(dict(params, **FIVE_STORY))
    assert (building.n_stories, building.n_dampers) == (5, 3)
    # dampers in stories 1, 3, 5: forces on floors (1), (2, 3), (4, 5)
    assert np.array_equal(building.damper_location != 0,
                          np.array([[1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1],
                                    [0, 0, 1]], bool))


@pytest.mark.parametrize('building, kind', DESIGNS)
def test_bank_size_and_structure_shape_follow_the_model(building_banks, building, kind):
    bank = building_banks[building, kind]
    m, p = bank.model.n_inputs, bank.model.n_outputs
    assert (m, p) == {'paper': (3, 3), 'two_story': (2, 2), 'five_story': (3, 5)}[building]
    assert bank.n_observers == n_observers(m, p) == m + 1 + p + 1
    assert bank.fault_names == fault_names(m, p)
    assert len(bank.fault_names) == m + p + 1
    for matrix in (bank.structure, bank.peak_gain, bank.dc_gain):
        assert matrix.shape == (m + p + 2, m + p + 1)
    assert bank.noise_gain.shape == bank.usable.shape == (m + p + 2,)
    assert [o.number for o in bank.observers] == list(range(1, m + p + 3))
    runner = ResidualBank(bank)
    residual = runner.step(np.zeros(p), np.zeros(m))
    assert len(residual) == m + p + 2 and all(r.shape == (p,) for r in residual)
    with pytest.raises(ValueError, match=f'observer {m + p + 3} is not in 1..{m + p + 2}'):
        ResidualBank(bank, (m + p + 3,))


@pytest.mark.parametrize('building, kind', DESIGNS)
def test_every_pole_that_runs_is_inside_the_unit_circle(building_banks, building, kind):
    for observer in building_banks[building, kind].observers:
        g = observer.design.generator
        if g.order:
            assert np.max(np.abs(np.linalg.eigvals(g.A))) < 1 - 1e-6, observer.number


@pytest.mark.parametrize('building, kind', DESIGNS)
def test_structure_pattern_is_what_each_observer_was_decoupled_from(building_banks,
                                                                   building, kind):
    bank = building_banks[building, kind]
    for i, observer in enumerate(bank.observers):
        if not bank.usable[i]:
            assert observer.design.generator.order == 0   # blind: nothing runs
            continue
        insensitive = {bank.fault_names[j] for j in np.flatnonzero(~bank.structure[i])}
        leak = LEAK_SHOWN_AS_SENSITIVE.get((building, kind), {}).get(observer.number, set())
        assert insensitive == set(observer.decoupled_from) - leak, observer.number


def plant_outputs(model, force_N, sensor_error_m_s, ground_m_s2):
    """y of the open-loop plant from x(0) = 0 (scipy.signal.dlsim), sensor errors added."""
    p, m = model.n_outputs, model.n_inputs
    system = (model.A, np.hstack([model.B, model.B_d]), model.C, np.zeros((p, m + 1)), 1.0)
    return dlsim(system, np.hstack([force_N, ground_m_s2[:, None]]))[1] + sensor_error_m_s


def injected_unknown_inputs(model, names, rng, n_samples):
    """Large random signals (with a step) on the named inputs: 1e5 N on a damper, 0.1 m/s
    on a sensor, 3 m/s^2 of ground acceleration."""
    force = np.zeros((n_samples, model.n_inputs))
    error = np.zeros((n_samples, model.n_outputs))
    ground = np.zeros(n_samples)
    for name in names:
        signal = rng.standard_normal(n_samples) + (np.arange(n_samples) > n_samples // 3)
        index = int(name.split('_')[1]) - 1 if name != GROUND_MOTION else None
        if name.startswith('actuator'):
            force[:, index] = 1e5 * signal
        elif name.startswith('sensor'):
            error[:, index] = 0.1 * signal
        else:
            ground = 3.0 * signal
    return plant_outputs(model, force, error, ground)


def invariance_run(bank, n_samples=2000, seed=0):
    """Per observer with unknown inputs: (number, max change of its residual, max change
    of every other residual, max effect of the injection on y) when all its unknown inputs
    are injected at once on top of a run with a random command and sensor noise."""
    model = bank.model
    rng = np.random.default_rng(seed)
    command = 2e4 * rng.standard_normal((n_samples, model.n_inputs))
    noise = 1e-4 * rng.standard_normal((n_samples, model.n_outputs))
    y = plant_outputs(model, command, noise, np.zeros(n_samples))
    baseline = run_bank(bank, y, command)
    results = []
    for i, observer in enumerate(bank.observers):
        if not observer.decoupled_from:
            continue
        dy = injected_unknown_inputs(model, observer.decoupled_from, rng, n_samples)
        changed = run_bank(bank, y + dy, command)
        change = np.array([np.abs(a - b).max() for a, b in zip(changed, baseline,
                                                                 strict=True)])
        results.append((observer.number, change[i], np.delete(change, i), np.abs(dy).max(),
                        np.abs(baseline[i]).max()))
    return results


@pytest.fixture(scope='module')
def invariance(building_banks):
    return {key: invariance_run(bank) for key, bank in building_banks.items()}


@pytest.mark.parametrize('building, kind', DESIGNS)
def test_residual_ignores_each_observers_unknown_inputs(invariance, building_banks,
                                                        building, kind):
    """Inject every unknown input of observer i at once, 1-5x the size of everything else
    in y: residual i changes by < 1e-9 of the injection's effect on y, while the residual
    it was running on was not zero (noise) and some other residual moves by > 1e-3."""
    bank = building_banks[building, kind]
    assert len(invariance[building, kind]) == sum(bool(o.decoupled_from)
                                                  for o in bank.observers)
    for number, own, others, effect, running in invariance[building, kind]:
        bound = KNOWN_LEAKS.get((building, kind), {}).get(number, 1e-9)
        assert own <= bound * effect, (number, own / effect)
        assert others.max() > 1e-3 * effect, number
        if bank.usable[number - 1]:
            assert running > 1e-5, number   # 1e-4 m/s sensor noise reaches it


@pytest.mark.xfail(strict=True, reason='5-story robust sensor observers leak 3e-10..1e-5 '
                   '(observable-part projection, see KNOWN_LEAKS)')
def test_five_story_robust_sensor_observers_decouple_to_1e_9(invariance):
    for number, own, _, effect, _ in invariance['five_story', 'robust']:
        assert own <= 1e-9 * effect, (number, own / effect)


@pytest.mark.parametrize('building, kind', [d for d in DESIGNS if d[0] != 'paper'])
def test_structure_matches_open_loop_simulation_of_other_buildings(building_banks,
                                                                   building, kind):
    """Fault by fault, as for the paper building above: decoupled rows stay at rounding,
    sensitive rows react (the structure matrix is what the simulation shows)."""
    bank = building_banks[building, kind]
    for fault in bank.fault_names:
        y, u = open_loop_record(bank.model, fault, n_samples=2000)
        residuals = run_bank(bank, y, u)
        check_against_structure(bank, fault, residuals,
                                leaking=tuple(KNOWN_LEAKS.get((building, kind), ())))


def test_two_story_robust_bank_does_not_exist_and_says_why(params):
    """With p = 2 sensors, decoupling sensor 1 and the ground motion (2 unknown inputs) is
    a square problem with an invariant zero outside the unit circle (the sampling zero of
    two nearly parallel channels, z = -1.09): no stable UIO exists. The design says so in
    one line; the zero is confirmed independently from the Rosenbrock pencil."""
    two_story = dict(params, **TWO_STORY, **{'uio.bank': 'robust'})
    with pytest.raises(UIODesignError, match=r'^robust bank, observer 4 \(sensor 1 .*not '
                                             r'detectable: unobservable mode\(s\) \[-1\.09\d*\]'
                       ) as error:
        bank_from_parameters(two_story)
    assert '\n' not in str(error.value)
    model = load_model(two_story)[1]
    A_a, _, C_a, E_zeta, lift = augment_sensor_fault(model.A, model.B, model.C, 0,
                                                     model.sample_time)
    E1 = np.hstack([lift @ model.B_d, E_zeta])
    n = A_a.shape[0]
    pencil = np.block([[A_a, E1], [C_a, np.zeros((2, 2))]])
    weight = np.block([[np.eye(n), np.zeros((n, 2))], [np.zeros((2, n + 2))]])
    zeros = eigvals(pencil, weight)
    zeros = zeros[np.isfinite(zeros)]
    assert np.any(np.abs(zeros + 1.0912) < 1e-3), zeros
    # the paper bank of the same building exists (observers decoupled from one input each)
    assert design_bank(model, dict(two_story, **{'uio.bank': 'paper'})).n_observers == 6


def test_riccati_failure_is_a_one_line_error_that_names_the_observer(params):
    """A 0.02 %-damped 5-story building: scipy's DARE finds no solution for one observer at
    r = 1e6; the error names the bank, the observer and the remedy, which works. (At 0.1 %
    the DARE failed with two BLAS threads and gave an unstable generator with one: this
    damping fails with both.)"""
    lightly_damped = shear_frame([2.0e6, 1.8e6, 1.6e6, 1.4e6, 1.2e6], [6e3] * 5,
                                 damper_stories=[1, 3, 5], damping_ratios=(0.0002, 0.0002))
    robust = dict(params, **lightly_damped, **{'uio.bank': 'robust'})
    with pytest.raises(UIODesignError, match=r'^robust bank, observer \d+ \(.*\): riccati K1 '
                                             r'failed on the \d+-state observable part .*'
                                             r'r = 1e\+06\): .*smaller noise weight') as error:
        bank_from_parameters(robust)
    assert '\n' not in str(error.value)
    smaller = bank_from_parameters(dict(robust, **{'uio.k1_noise_weight': 1e2}))
    assert smaller.n_observers == 10


def test_bank_from_matrices_equals_the_parameter_file_adapter(params, banks):
    """A notebook designs the bank from arrays and named settings, no YAML keys: the same
    residuals, bit for bit, as bank_from_parameters (riccati ignores the bandwidth)."""
    model = load_model(params)[1]
    matrices = DiscreteModel(A=model.A.copy(), B=model.B.copy(), B_d=model.B_d.copy(),
                             C=model.C.copy(), sample_time=1e-3)
    settings = DesignSettings(kind='robust', k1_method='riccati', process_weight=1.0,
                              noise_weight=1e6, bandwidth_rad_s=None,
                              structure_threshold=1e-6, band_hz=[0.1, 20.0],
                              measurement_noise_std_m_s=1e-4)
    bank = design_bank(matrices, settings)
    y, u = open_loop_record(model, 'sensor_2', n_samples=500)
    for ours, adapter in zip(run_bank(bank, y, u), run_bank(banks['robust'], y, u),
                             strict=True):
        assert np.array_equal(ours, adapter)
    assert np.array_equal(bank.structure, banks['robust'].structure)


@pytest.mark.parametrize('change, message', [
    ({'kind': 'hybrid'}, r'uio.bank: .hybrid. is not one of paper, robust, both'),
    ({'noise_weight': None}, r'uio.k1_noise_weight must be positive, got None'),
    ({'k1_method': 'place', 'bandwidth_rad_s': None}, r'uio.k1_bandwidth_rad_s must be'),
    ({'process_weight': -1.0}, r'uio.k1_process_weight must be positive'),
    ({'structure_threshold': 1.0}, r'uio.structure_threshold must be in \(0, 1\)'),
    ({'band_hz': (20.0, 0.1)}, r'uio.band_hz: need \[low, high\]'),
])
def test_bad_settings_are_one_line_errors(change, message):
    good = dict(kind='robust', k1_method='riccati', process_weight=1.0, noise_weight=1e6,
                bandwidth_rad_s=None, structure_threshold=1e-6, band_hz=(0.1, 20.0),
                measurement_noise_std_m_s=1e-4)
    DesignSettings(**good)
    with pytest.raises(ParameterError, match=message) as error:
        DesignSettings(**dict(good, **change))
    assert '\n' not in str(error.value)


def test_band_above_the_models_nyquist_is_refused(params, banks):
    settings = replace(banks['robust'].settings, band_hz=(0.1, 600.0))
    with pytest.raises(ParameterError, match=r'<= 500 Hz \(Nyquist\)'):
        design_bank(load_model(params)[1], settings)
