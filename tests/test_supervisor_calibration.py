"""Calibration files (written by `calibrate`, named by the parameter file) read back bit for
bit and belong to one bank design and one set of settings; the supervisor config can be
built from arrays without parameter keys, equal to the parameter adapter's."""

import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest
import yaml

from fdi_evaluation import calibrate_command
from fdi_evaluation import closed_loop as offline
from fdi_supervisor import calibration as cal_module
from fdi_supervisor.calibration import (
    CALIBRATION_SETTINGS,
    Calibration,
    DesignFingerprint,
    read_calibration_file,
    shipped_config_dir,
    write_calibration_file,
)
from fdi_supervisor.supervisor import SupervisorConfigError, make_supervisor_config, supervise
from sil_common.parameters import ParameterError, default_parameter_file, load_parameters


@pytest.fixture(scope='module')
def shipped():
    params = load_parameters()
    return params, offline.design(params)


def fake_calibration(rng, n_obs=8, p=3):
    a = rng.normal(size=(n_obs, p, p))
    return Calibration(covariance=a @ a.transpose(0, 2, 1),
                       noise_threshold=rng.uniform(1, 2, n_obs),
                       output_gain=rng.uniform(0, 9, n_obs), input_gain=rng.uniform(0, 1, n_obs),
                       degrees_of_freedom=rng.uniform(10, 30, n_obs), scale=np.ones(n_obs),
                       quiet_samples=17, excited_samples=23,
                       design=DesignFingerprint('robust', n_obs, p, (True,) * n_obs,
                                                tuple(rng.uniform(0, 1, n_obs))),
                       settings=dict(zip(CALIBRATION_SETTINGS, rng.uniform(0, 1, 4),
                                         strict=True)))


def config_fields_equal(a, b):
    for name in ('structure', 'required', 'fault_names', 'sample_time_ns', 'warmup_samples',
                 'max_gap_samples', 'confirm_time_ns', 'episode_timeout_ns', 'release_time_ns',
                 'ground_motion_level_m_s', 'mismatch_signature', 'mismatch_level_m_s',
                 'mismatch_bound', 'leakage_ratio', 'isolation_window_ns', 'episode_hold_ns',
                 'ending_faults'):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in ('noise_threshold', 'output_gain', 'input_gain', 'usable', 'window_samples',
                 'excitation_time_constant_s', 'sample_time_s'):
        assert np.array_equal(getattr(a.evaluation, name), getattr(b.evaluation, name)), name
    for wa, wb in zip(a.evaluation.whitening, b.evaluation.whitening, strict=True):
        assert wa.tobytes() == wb.tobytes() and wa.shape == wb.shape


def test_calibration_file_reads_back_bit_for_bit(tmp_path):
    cal = fake_calibration(np.random.default_rng(0))
    path = write_calibration_file(tmp_path / 'calibration_robust.yaml', cal)
    back = read_calibration_file(path)
    for name in ('covariance', 'noise_threshold', 'output_gain', 'input_gain'):
        assert getattr(back, name).tobytes() == np.asarray(getattr(cal, name)).tobytes(), name
    assert back.design == cal.design and back.settings == cal.settings
    assert (back.quiet_samples, back.excited_samples) == (17, 23)
    assert np.array_equal(back.degrees_of_freedom, cal.degrees_of_freedom)
    # plain YAML for any reader: the same numbers through yaml alone, and the report kept
    document = yaml.safe_load(path.read_text())
    assert np.array_equal(document['noise_threshold'], cal.noise_threshold)
    assert document['report']['quiet_samples'] == 17
    assert path.read_text().startswith('# Supervisor calibration of the robust UIO bank')
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ['calibration_robust.yaml']


def test_writing_is_atomic_keeps_the_mode_and_follows_a_link(tmp_path, monkeypatch):
    real = tmp_path / 'source' / 'calibration_robust.yaml'
    real.parent.mkdir()
    first, second = (fake_calibration(np.random.default_rng(s)) for s in (1, 2))
    write_calibration_file(real, first)
    os.chmod(real, 0o640)
    link = tmp_path / 'installed.yaml'
    link.symlink_to(real)
    write_calibration_file(link, second)        # a --symlink-install build: the source
    assert link.is_symlink() and np.array_equal(read_calibration_file(real).noise_threshold,
                                                second.noise_threshold)
    assert stat.S_IMODE(real.stat().st_mode) == 0o640
    before = real.read_bytes()

    def broken_dump(*args, **kwargs):
        raise OSError('disk full')
    monkeypatch.setattr(cal_module.yaml, 'safe_dump', broken_dump)
    with pytest.raises(OSError, match='disk full'):
        write_calibration_file(real, first)
    assert real.read_bytes() == before                      # the old file, whole
    assert sorted(p.name for p in real.parent.iterdir()) == ['calibration_robust.yaml']


def copy_of_shipped(tmp_path, kind='robust', edit=None) -> Path:
    path = tmp_path / f'calibration_{kind}.yaml'
    document = yaml.safe_load((shipped_config_dir() / f'calibration_{kind}.yaml').read_text())
    if edit:
        edit(document)
    path.write_text(yaml.safe_dump(document))
    return path


def test_calibration_of_another_design_is_refused(shipped, tmp_path):
    params, bank = shipped
    offline.supervisor_config(params, bank)       # the shipped calibration fits

    def other_gain(document):
        document['design_fingerprint']['noise_gain'][4] *= 1.01
    path = copy_of_shipped(tmp_path, edit=other_gain)
    with pytest.raises(ParameterError, match='noise gain of observer 5 differs.*run '
                                             '`calibrate` again'):
        offline.supervisor_config({**params, 'supervisor.calibration_files.robust': str(path)},
                                  bank)
    paper = str(shipped_config_dir() / 'calibration_paper.yaml')
    with pytest.raises(ParameterError, match='made for the paper bank.*run `calibrate` again'):
        offline.supervisor_config({**params, 'supervisor.calibration_files.robust': paper}, bank)


@pytest.mark.parametrize('edit, problem', [
    (lambda d: d.pop('settings'), 'malformed calibration file'),
    (lambda d: d['noise_threshold'].pop(), 'noise_threshold must be 8 finite values'),
    (lambda d: d.update(format=2), 'not a calibration file of format 1'),
])
def test_a_broken_calibration_file_is_a_one_line_error(shipped, tmp_path, edit, problem):
    params, bank = shipped
    path = copy_of_shipped(tmp_path, edit=edit)
    with pytest.raises(ParameterError, match=problem) as error:
        offline.supervisor_config({**params, 'supervisor.calibration_files.robust': str(path)},
                                  bank)
    assert str(path) in str(error.value) and '\n' not in str(error.value)


def test_relative_names_are_looked_up_beside_the_parameter_file_first(shipped, tmp_path):
    params, bank = shipped

    def raised(document):
        document['noise_threshold'] = [t + 1.0 for t in document['noise_threshold']]
    copy_of_shipped(tmp_path, edit=raised)
    beside = offline.supervisor_config(params, bank, [tmp_path])
    fallback = offline.supervisor_config(params, bank, [tmp_path / 'elsewhere'])
    np.testing.assert_array_equal(beside.evaluation.noise_threshold,
                                  fallback.evaluation.noise_threshold + 1.0)
    assert np.array_equal(fallback.evaluation.noise_threshold,
                          read_calibration_file(shipped_config_dir() / 'calibration_robust.yaml')
                          .noise_threshold)
    missing = {**params, 'supervisor.calibration_files.robust': 'mine.yaml'}
    with pytest.raises(ParameterError, match=f'calibration file mine.yaml not found in '
                                             f'{tmp_path}, .*: run `calibrate`'):
        offline.supervisor_config(missing, bank, [tmp_path])
    assert cal_module.params_file_dirs(['x', '--ros-args', '--params-file', '/a/p.yaml',
                                        '--params-file', '/b/q.yaml']) == [Path('/b'),
                                                                            Path('/a')]


def test_constants_left_in_an_old_parameter_file_are_refused(shipped):
    params, bank = shipped
    old = {**params, 'supervisor.calibration.robust.noise_threshold': [1.0] * 8}
    with pytest.raises(ParameterError, match='calibration_files.robust names: run `calibrate`'):
        offline.supervisor_config(old, bank)


def test_config_from_arrays_equals_the_parameter_adapter(shipped):
    params, bank = shipped
    cal = read_calibration_file(shipped_config_dir() / 'calibration_robust.yaml')
    # a notebook user's call: arrays and the numbers of the parameter file, no keys
    by_hand = make_supervisor_config(
        residual_covariance_m2_s2=cal.covariance, noise_threshold=cal.noise_threshold,
        output_gain_s_per_m=cal.output_gain, input_gain_per_N=cal.input_gain,
        structure=bank.structure, fault_names=bank.fault_names, sample_time_s=1e-3,
        window_s=0.01, excitation_time_constant_s=0.2, warmup_s=0.5, max_gap_samples=10,
        confirm_time_s=0.05, episode_timeout_s=1.0, release_time_s=0.0,
        ground_motion_level_m_s=5e-3, mismatch_level_m_s=5e-4, mismatch_bound=200.0,
        peak_gain=bank.peak_gain, sensitivity_ratio=0.01, leakage_ratio=0.01,
        isolation_window_s=1.0,
        episode_hold_s=1.0, dc_gain=bank.dc_gain)
    assert by_hand.ending_faults == ('sensor_1', 'sensor_2', 'sensor_3')
    # (the uncertainty threshold, on by default, is the adapter's addition: off here)
    adapted = offline.supervisor_config(dict(params, **{'supervisor.mismatch_hypothesis': True,
                                                        'supervisor.uncertainty_threshold': False}),
                                        bank)
    config_fields_equal(by_hand, adapted)
    rng = np.random.default_rng(8)
    n = 800
    t = np.arange(n) * 1_000_000
    r, y, u = (rng.normal(scale=1e-4, size=(n, 8, 3)), rng.normal(scale=1e-3, size=(n, 3)),
               rng.normal(size=(n, 3)))
    r[600:, :, 1] += 5e-3
    a, b = supervise(by_hand, t, r, y, u), supervise(adapted, t, r, y, u)
    assert np.array_equal(a.levels, b.levels) and a.changes == b.changes
    assert np.array_equal(a.evaluation, b.evaluation, equal_nan=True)


@pytest.mark.parametrize('argument, value, problem', [
    ('window_s', 1e-4, 'must be at least one sample'),
    ('warmup_s', -1.0, 'must be >= 0'),
    ('max_gap_samples', 2.5, 'must be a whole number'),
    ('excitation_time_constant_s', 0.0, 'must be > 0'),
    ('episode_hold_s', -1.0, 'must be >= 0'),
])
def test_a_bad_setting_is_named(shipped, argument, value, problem):
    params, bank = shipped
    cal = read_calibration_file(shipped_config_dir() / 'calibration_robust.yaml')
    settings = dict(sample_time_s=1e-3, window_s=0.01, excitation_time_constant_s=0.2,
                    warmup_s=0.5, max_gap_samples=10, confirm_time_s=0.05,
                    episode_timeout_s=1.0, release_time_s=0.0, ground_motion_level_m_s=5e-3)
    with pytest.raises(SupervisorConfigError, match=f'^{argument}: {problem}'):
        make_supervisor_config(
            residual_covariance_m2_s2=cal.covariance, noise_threshold=cal.noise_threshold,
            output_gain_s_per_m=cal.output_gain, input_gain_per_N=cal.input_gain,
            structure=bank.structure, fault_names=bank.fault_names,
            **{**settings, argument: value})
    if argument not in ('window_s', 'excitation_time_constant_s'):   # those: calibrated
        with pytest.raises(ParameterError, match=f'^parameter supervisor.{argument}: {problem}'):
            offline.supervisor_config({**params, f'supervisor.{argument}': value}, bank)


def test_calibrate_writes_its_file_and_leaves_the_parameter_file_alone(tmp_path, capsys):
    params_file = tmp_path / 'params.yaml'
    shutil.copy(default_parameter_file(), params_file)
    before = params_file.read_text()
    shipped_file = shipped_config_dir() / 'calibration_robust.yaml'
    shipped_bytes = shipped_file.read_bytes()
    status = calibrate_command.main(['--params-file', str(params_file), '--bank', 'robust',
                                     '--runs', '1', '--stiffness', '1.0', '--duration-s', '1.5'])
    assert status == 0, capsys.readouterr().err
    written = tmp_path / 'calibration_robust.yaml'
    assert f'wrote {written}' in capsys.readouterr().out
    assert params_file.read_text() == before and shipped_file.read_bytes() == shipped_bytes
    params = load_parameters(params_file)
    bank = offline.design(params)
    config = offline.supervisor_config(params, bank, [tmp_path])
    new = read_calibration_file(written)
    assert np.array_equal(config.evaluation.noise_threshold, new.noise_threshold)
    assert not np.array_equal(new.noise_threshold,
                              read_calibration_file(shipped_file).noise_threshold)
    assert new.quiet_samples == 1000 and new.excited_samples == 1000    # 1.5 s - 0.5 s
    assert new.design == DesignFingerprint.of(bank)
    assert calibrate_command.main(['--params-file', str(params_file), '--bank', 'robust',
                                   '--output-dir', str(tmp_path / 'none')]) == 2
    assert 'no such directory' in capsys.readouterr().err
