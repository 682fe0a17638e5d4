"""The calibration written into a parameter file reads back, and belongs to its bank."""

import shutil

import numpy as np
import pytest

from fdi_evaluation import closed_loop as offline
from fdi_supervisor.calibration import Calibration, write_calibration
from sil_common.parameters import ParameterError, default_parameter_file, load_parameters


def fake_calibration(rng, n_obs=8, p=3):
    a = rng.normal(size=(n_obs, p, p))
    return Calibration(covariance=a @ a.transpose(0, 2, 1),
                       noise_threshold=rng.uniform(1, 2, n_obs),
                       output_gain=rng.uniform(0, 9, n_obs), input_gain=rng.uniform(0, 1, n_obs),
                       degrees_of_freedom=np.ones(n_obs), scale=np.ones(n_obs), quiet_samples=1,
                       excited_samples=1, bank_noise_gain=rng.uniform(0, 1, n_obs))


def test_written_calibration_reads_back_and_keeps_the_rest_of_the_file(tmp_path):
    path = tmp_path / 'params.yaml'
    shutil.copy(default_parameter_file(), path)
    before = load_parameters(path)
    cal = fake_calibration(np.random.default_rng(0))
    keep = {'paper': {'noise_threshold': [1.0] * 8}}
    write_calibration(path, {'robust': cal}, keep)
    after = load_parameters(path)
    for key, value in offline.calibration_parameters(cal, 'robust').items():
        np.testing.assert_allclose(after[key], value, rtol=1e-9)
    assert after['supervisor.calibration.paper.noise_threshold'] == [1.0] * 8
    untouched = [k for k in before if not k.startswith('supervisor.calibration.')]
    assert all(after[k] == before[k] for k in untouched)
    assert path.read_text().count('# >>> calibration') == 1


def test_calibration_of_another_bank_design_is_refused():
    params = load_parameters()
    bank = offline.design(params)
    offline.supervisor_config(params, bank)       # the shipped calibration fits
    key = f'supervisor.calibration.{bank.kind}.bank_noise_gain'
    params[key] = [g * 1.01 for g in params[key]]
    with pytest.raises(ParameterError, match='run `calibrate` again'):
        offline.supervisor_config(params, bank)
