"""The diagnostic_aggregator configuration shipped in fdi_supervisor/config.

The YAML is read the way the aggregator of Jazzy reads it: rcl parses the params file for
a node named ``analyzers`` that declares every override, and the analyzers are rebuilt from
the flat parameters by the rules of AnalyzerGroup::init and GenericAnalyzer::init/match
(ros/diagnostics, branch ros2-jazzy, src/analyzer_group.cpp, src/generic_analyzer.cpp).
The status names are those the nodes' updaters produce, taken from the nodes themselves.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import rclpy
from ament_index_python.packages import get_package_share_directory
from ros_harness import ros_graph

from sil_common.diagnostics import run_tasks

# the installed copy (setup.py data_files), where `ros2 run ... --params-file` finds it
AGGREGATOR_YAML = (Path(get_package_share_directory('fdi_supervisor')) / 'config'
                   / 'diagnostic_aggregator.yaml')
KNOWN_TYPES = {'diagnostic_aggregator/GenericAnalyzer', 'diagnostic_aggregator/AnalyzerGroup',
               'diagnostic_aggregator/DiscardAnalyzer', 'diagnostic_aggregator/IgnoreAnalyzer'}


@dataclass
class GenericAnalyzer:
    """The parameters GenericAnalyzer::init reads, and its match()."""

    breadcrumb: str
    path: str = ''
    startswith: list[str] = field(default_factory=list)
    contains: list[str] = field(default_factory=list)
    regex: list[str] = field(default_factory=list)
    expected: list[str] = field(default_factory=list)   # only reported Missing, see match

    def match(self, name: str) -> bool:
        # init() fills regex_, startswith_ (also from find_and_remove_prefix) and contains_;
        # `expected` only adds StatusItems, and no parameter fills name_ or expected_, so
        # those two loops of match() never succeed on Jazzy.
        return (any(re.fullmatch(r, name) for r in self.regex)
                or any(name.startswith(s) for s in self.startswith)
                or any(c in name for c in self.contains))


def analyzers_from_parameters(parameters: dict[str, object], breadcrumb: str = '') -> list:
    """AnalyzerGroup::init over the flat parameters under ``breadcrumb``."""
    prefix = breadcrumb + '.' if breadcrumb else ''
    mine = {k[len(prefix):]: v for k, v in parameters.items() if k.startswith(prefix)}
    found = []
    for ns in sorted({key.split('.')[0] for key in mine if '.' in key}):
        kind, path = mine.get(f'{ns}.type'), mine.get(f'{ns}.path')
        if kind is None or path is None:
            continue                    # the group creates an analyzer only with both
        assert kind in KNOWN_TYPES, f'{ns}: unknown analyzer type {kind}'
        crumb = prefix + ns
        if kind.endswith('AnalyzerGroup'):
            found += analyzers_from_parameters(parameters, crumb + '.analyzers')
            continue
        own = {k[len(crumb) + 1:]: v for k, v in parameters.items() if k.startswith(crumb + '.')}
        analyzer = GenericAnalyzer(crumb, path, list(own.get('startswith', [])),
                                   list(own.get('contains', [])), list(own.get('regex', [])),
                                   list(own.get('expected', [])))
        analyzer.startswith += list(own.get('find_and_remove_prefix', []))
        found.append(analyzer)
    return found


def load_analyzers(path: Path = AGGREGATOR_YAML) -> list[GenericAnalyzer]:
    """The analyzers the aggregator node would build from ``path`` (rcl parses it)."""
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    try:
        node = rclpy.create_node('analyzers', context=context,
                                 automatically_declare_parameters_from_overrides=True)
        parameters = {name: p.value for name, p in node.get_parameters_by_prefix('').items()
                      if name != 'use_sim_time'}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return analyzers_from_parameters(parameters)


def matching(analyzers, name: str) -> list[str]:
    return [a.path for a in analyzers if a.match(name)]


def node_status_names(tmp_path) -> list[str]:
    """Every status name the graph's nodes publish, from their own updaters (the
    eight-process bank's nodes are renamed uio_observer_<i> by run_sil)."""
    from building_sim.nodes.simulator import SimulatorNode
    from fdi_supervisor.nodes.supervisor import SupervisorNode
    from lqr_controller.nodes.controller import ControllerNode
    from sil_bag.nodes.recorder import Recorder
    from uio_bank.nodes.bank import UioBankNode
    from uio_bank.nodes.observer import UioObserverNode

    names = []
    with ros_graph('observer:=3'):
        nodes = [SimulatorNode(), ControllerNode(), UioBankNode(), SupervisorNode(),
                 Recorder(tmp_path / 'bag', None, overwrite=False),
                 UioObserverNode()]
        try:
            for node in nodes:
                names += [s.name for s in run_tasks(node.health.tasks, node.get_name())]
            observer = nodes[-1]
            names += [s.name for s in run_tasks(observer.health.tasks, 'uio_observer_3')]
        finally:
            nodes[4].close()
            for node in nodes:
                node.destroy_node()
    return names


def test_yaml_builds_the_five_groups_with_a_way_to_match():
    analyzers = load_analyzers()
    assert [a.path for a in analyzers] == ['Dampers', 'Fault diagnosis', 'Monitor nodes',
                                           'Recorder', 'Building sensors']   # sorted by key
    for analyzer in analyzers:
        assert analyzer.startswith or analyzer.contains or analyzer.regex, analyzer


def test_every_status_the_nodes_publish_matches_exactly_one_analyzer(tmp_path):
    analyzers = load_analyzers()
    names = node_status_names(tmp_path)
    assert len(names) == len(set(names))
    for name in names:
        assert re.fullmatch(r'[a-z][a-z0-9_]*: [a-z][a-z0-9_ ]*', name), name   # REP-107
        assert len(matching(analyzers, name)) == 1, (name, matching(analyzers, name))
    groups = {name: matching(analyzers, name)[0] for name in names}
    assert groups['supervisor: sensor_3'] == 'Building sensors'
    assert groups['supervisor: actuator_1'] == 'Dampers'
    assert groups['supervisor: fdi'] == groups['supervisor: evaluation'] == 'Fault diagnosis'
    assert groups['supervisor: inputs'] == groups['uio_observer_3: inputs'] == 'Monitor nodes'
    assert groups['recorder: gaps'] == 'Recorder'
    assert {n.split(':')[0] for n in names} == {'simulator', 'controller', 'uio_bank',
                                                'supervisor', 'recorder', 'uio_observer',
                                                'uio_observer_3'}


def test_matcher_follows_jazzy_on_names_it_does_not_know(tmp_path):
    """A name no rule covers matches nothing (it would go to Other), and on Jazzy an
    analyzer that only lists `expected` names matches none of them."""
    analyzers = load_analyzers()
    assert matching(analyzers, 'foxglove_bridge: clients') == []
    extra = tmp_path / 'expected_only.yaml'
    extra.write_text("analyzers:\n  ros__parameters:\n    path: X\n    only:\n"
                     "      type: diagnostic_aggregator/GenericAnalyzer\n      path: Only\n"
                     "      expected: ['controller: measurement input']\n"
                     "    both:\n      type: diagnostic_aggregator/GenericAnalyzer\n"
                     "      path: Both\n      contains: ['measurement']\n"
                     "      regex: ['^sim.*plant$']\n")
    custom = load_analyzers(extra)
    assert matching(custom, 'controller: measurement input') == ['Both']
    assert matching(custom, 'simulator: plant') == ['Both']
    assert matching(custom, 'simulator: plant x') == []


@pytest.mark.parametrize('text, problem', [
    ('analyzers:\n  ros__parameters:\n    a:\n      type: diagnostic_aggregator/Nope\n'
     '      path: A\n      startswith: [x]\n', 'unknown analyzer type'),
])
def test_a_wrong_analyzer_type_is_caught(tmp_path, text, problem):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(text)
    with pytest.raises(AssertionError, match=problem):
        load_analyzers(bad)
