"""Plant model: the paper's matrices, the drift transform and the exact discretisation."""

import numpy as np
import pytest
from scipy.signal import cont2discrete

from sil_common.model import BuildingModel, discretise, load_model
from sil_common.parameters import ParameterError, load_parameters


@pytest.fixture(scope='module')
def params():
    return load_parameters()


def test_matches_scipy_cont2discrete(params):
    model, discrete = load_model(params)
    inputs = np.hstack([model.B_c, model.M_c])
    A, B, C, _, _ = cont2discrete((model.A_c, inputs, model.C, np.zeros((3, 4))),
                                  discrete.sample_time, method='zoh')
    np.testing.assert_allclose(discrete.A, A, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(discrete.B, B[:, :3], rtol=1e-10, atol=1e-20)
    np.testing.assert_allclose(discrete.B_d, B[:, 3:], rtol=1e-10, atol=1e-20)
    np.testing.assert_array_equal(discrete.C, C)


def test_drift_coordinates_are_the_floor_differences(params):
    """x = T x_I (eq. 4): simulate the floor model and compare with the drift model."""
    model = BuildingModel.from_parameters(params)
    rng = np.random.default_rng(0)
    x_floor = rng.standard_normal(6)
    u, a_g = rng.standard_normal(3), 0.7
    floor_rate = model.A_I @ x_floor + model.B_I @ u + model.M_I[:, 0] * a_g
    q, v = x_floor[:3], x_floor[3:]
    drift = np.concatenate([q - np.r_[0.0, q[:2]], v - np.r_[0.0, v[:2]]])
    drift_rate = model.A_c @ drift + model.B_c @ u + model.M_c[:, 0] * a_g
    expected = np.concatenate([floor_rate[:3] - np.r_[0.0, floor_rate[:2]],
                               floor_rate[3:] - np.r_[0.0, floor_rate[3:5]]])
    np.testing.assert_allclose(drift_rate, expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(model.C, np.hstack([np.zeros((3, 3)), np.eye(3)]))


def test_paper_values_and_shapes_come_from_the_file(params):
    model = BuildingModel.from_parameters(params)
    assert model.n_stories == 3 and model.n_dampers == 3
    np.testing.assert_array_equal(model.mass, 6e3 * np.eye(3))
    assert model.stiffness[1, 2] == -1.6e6 and model.damping[2, 2] == 7.2e3
    # the open-loop building is stable and lightly damped
    assert np.all(np.abs(np.linalg.eigvals(discretise(model, 1e-3).A)) < 1)


def test_n_stories_and_m_dampers_follow_the_file(params):
    two_story = dict(params)
    two_story.update({'building.story_mass_kg': [1e3, 1e3],
                      'building.stiffness_N_per_m': [2e6, -1e6, -1e6, 1e6],
                      'building.damping_N_s_per_m': [2e3, -1e3, -1e3, 1e3],
                      'building.damper_location': [-1.0, 0.0]})
    model, discrete = load_model(two_story)
    assert (model.n_stories, model.n_dampers) == (2, 1)
    assert discrete.A.shape == (4, 4) and discrete.B.shape == (4, 1)


@pytest.mark.parametrize('key, value, fragment', [
    ('building.stiffness_N_per_m', [1.0, 2.0], 'expected 3x3'),
    ('building.story_mass_kg', [6e3, -1.0, 6e3], 'positive masses'),
    ('building.damping_N_s_per_m', [1.0, 2.0, 0, 0, 1, 0, 0, 0, 1], 'not symmetric'),
    ('building.damper_location', ['a'], 'expected a number'),
    ('sample_time_s', 0.0, 'positive'),
])
def test_bad_parameters_are_named(params, key, value, fragment):
    bad = dict(params, **{key: value})
    with pytest.raises(ParameterError, match=fragment) as error:
        load_model(bad)
    assert key.split('.')[-1] in str(error.value)
