"""What a node pays at start: no module it does not use at run time, and the parameter files
parsed by libyaml.

scipy.signal (with scipy.stats, which it imports) costs a process ~0.75 s of CPU to import
and scipy.optimize ~0.4 s; the nodes step sample by sample and need neither (the batch
paths and the calibration import them where they are called). The recorder needs no scipy
at all (~0.3 s): the bank's size comes from the building's sizes, not its discretisation.
Each node is built in a fresh interpreter from the shipped parameter file, so an import
that comes back at the top of a module fails here. The loader is checked against PyYAML's
pure-Python one on every YAML file the packages ship, and a malformed parameter file is a
one-line error naming its line (PyYAML's own message takes several lines).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from building_variants import FIVE_STORY, TWO_STORY
from scipy import stats

from fdi_supervisor.evaluation import chi2_noise_threshold
from sil_common import contract
from sil_common.model import load_model
from sil_common.parameters import (
    ParameterError,
    default_parameter_file,
    load_parameters,
    load_yaml,
)

HEAVY = ('scipy.signal', 'scipy.stats', 'scipy.optimize')
ROOT = Path(__file__).resolve().parent.parent
MR_PARAMS = default_parameter_file().with_name('sil_params_mr.yaml')
# (module, node class): every node of the graph and of the eight-node form, built one after
# another in one interpreter; the recorder first (it must load no scipy at all)
NODES = [('sil_bag.nodes.recorder', 'Recorder'),
         ('building_sim.nodes.simulator', 'SimulatorNode'),
         ('lqr_controller.nodes.controller', 'ControllerNode'),
         ('uio_bank.nodes.bank', 'UioBankNode'),
         ('uio_bank.nodes.observer', 'UioObserverNode'),
         ('fdi_supervisor.nodes.supervisor', 'SupervisorNode'),
         ('fdi_supervisor.nodes.monitor', None)]
BUILD = """
import json, sys
from pathlib import Path
import rclpy
nodes, bag, params = json.loads(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:]
rclpy.init(args=['--ros-args', *params, '-p', 'observer:=3'])
loaded = {}
for module_name, class_name in nodes:
    module = __import__(module_name, fromlist=['_'])
    if class_name == 'Recorder':
        module.Recorder(bag, None, overwrite=False).close()
    elif class_name:
        getattr(module, class_name)().destroy_node()
    loaded[module_name] = sorted(n for n in sys.modules if n == 'scipy' or n.startswith('scipy.'))
rclpy.shutdown()
print(json.dumps(loaded))
"""


def scipy_loaded_after_each(nodes, tmp_path, *params: str) -> dict[str, list[str]]:
    """Module -> the scipy modules loaded once its node is built (and every one before)."""
    environment = dict(os.environ, ROS_DOMAIN_ID=str(os.getpid() % 100 + 101))
    done = subprocess.run([sys.executable, '-c', BUILD, json.dumps(nodes), str(tmp_path / 'bag'),
                           *params], capture_output=True, text=True, timeout=120,
                          env=environment)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def heavy(modules: list[str]) -> list[str]:
    return [m for m in modules if m in HEAVY]


def test_every_node_starts_without_scipy_signal_stats_or_optimize(tmp_path):
    loaded = scipy_loaded_after_each(NODES, tmp_path, '--params-file',
                                     str(default_parameter_file()))
    assert loaded['sil_bag.nodes.recorder'] == []          # the recorder: no scipy at all
    for module, _ in NODES:
        assert heavy(loaded[module]) == [], module
    assert 'scipy.linalg' in loaded['building_sim.nodes.simulator']    # the check sees scipy


def test_the_mr_building_s_nodes_start_without_them(tmp_path):
    # MR dampers: the damper model, the clipped-optimal law, the extended design
    nodes = [NODES[1], NODES[2], NODES[3], NODES[5]]
    loaded = scipy_loaded_after_each(nodes, tmp_path, '--params-file',
                                     str(default_parameter_file()), '--params-file',
                                     str(MR_PARAMS))
    for module, _ in nodes:
        assert heavy(loaded[module]) == [], module


@pytest.mark.parametrize('overrides', [{}, TWO_STORY, FIVE_STORY], ids=['paper', '2', '5'])
def test_bank_size_from_the_sizes_is_the_discretised_model_s(overrides):
    params = {**load_parameters(default_parameter_file()), **overrides}
    _, model = load_model(params)
    assert contract.bank_size(params) == contract.n_observers(model.n_inputs, model.n_outputs)
    assert contract.bank_size(params) == len(overrides.get(
        'building.story_mass_kg', [0] * 3)) + model.n_inputs + 2


def shipped_yaml_files() -> list[Path]:
    files = sorted((ROOT / 'ros2_ws' / 'src').glob('*/*/**/*.yaml'))
    return [f for f in files if '/build/' not in str(f)]


def test_load_yaml_reads_every_shipped_file_as_pyyaml_does():
    files = shipped_yaml_files()
    assert len(files) >= 10     # parameter, calibration, scenario and damper files
    for path in files:
        text = path.read_text()
        assert load_yaml(text) == yaml.load(text, Loader=yaml.SafeLoader), path


@pytest.mark.parametrize('text', ['a: [1\n', 'a: b: c\n', 'a:\n\t- 1\n', '{a: 1',
                                  '!!python/object:os.system ls\n'])
def test_load_yaml_refuses_what_safe_load_refuses(text):
    with pytest.raises(yaml.YAMLError):
        yaml.load(text, Loader=yaml.SafeLoader)
    with pytest.raises(yaml.YAMLError):
        load_yaml(text)


# (text, the line of its problem): an unclosed list whose end is the stream's end on the
# next line, a second mapping on one line, a tab at a line's start, a list left open
MALFORMED = [('a: [1\n', 2), ('a: b: c\n', 1), ('a:\n\t- 1\n', 2),
             ('x:\n  ros__parameters:\n    a: 1\n  b: [\n', 5)]


@pytest.mark.parametrize('text, line', MALFORMED)
def test_a_malformed_parameter_file_is_a_one_line_error_naming_its_line(tmp_path, text, line):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    with pytest.raises(ParameterError) as error:
        load_parameters(path)
    message = str(error.value)
    assert '\n' not in message
    assert message.startswith(f'{path}:{line}: not valid YAML: '), message
    assert len(message) > len(f'{path}:{line}: not valid YAML: ') + 5      # the problem, named


def test_the_chi2_threshold_is_scipy_stats_isf_to_the_bit():
    # chdtri is what scipy.stats.chi2.isf calls; the node uses it without importing stats
    for alpha in (0.2, 1e-2, 1e-3, 1e-5, 1e-9):
        for nu in (1.0, 2.5, 24.0, 101.3, 3000.0):
            for scale, shift in ((None, 0.0), (0.013, 0.2)):
                expected = np.sqrt((1 / nu if scale is None else scale)
                                   * stats.chi2.isf(alpha, nu) + shift)
                assert chi2_noise_threshold(nu, alpha, scale, shift) == expected
