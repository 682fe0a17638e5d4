"""Campaign specs: a YAML grid of closed-loop runs, expanded to a list of run specs.

A spec is a scenario whose values may be lists, plus the campaign's own keys (see
docs/campaigns.md for the reference)::

    name: quick
    scenario: elcentro                     # shipped name(s) or scenario file(s)
    duration_s: 6.0                        # optional: overrides the scenarios' durations
    bank: [paper, robust]
    ground_motion:                         # optional: replaces the scenarios' motions
      - {kind: elcentro, peak_m_s2: [0.5, 1.0]}
      - {kind: csv, file: quake.csv, dt_s: 0.01}
    sensor_noise: {seed: {first: 1, count: 3}}
    model_mismatch: {stiffness_scale: [0.95, 1.0, 1.05]}
    faults:
      - {component: sensors, kind: bias, magnitude: [1.0e-3, 1.0e-2], start_s: 3.0}
    fault_free: true                       # also every combination without a fault
    metrics: {isolation_deadline_s: 1.0, probability: 0.95}

Every combination of the listed values is one run. A run spec is a flat mapping of JSON
scalars (the columns of the results table); its ``run_id`` is a hash of its content
(files enter by the SHA-256 of their bytes, not by their path), so a resumed campaign
recognises the runs it has finished. Errors are ``SpecError``: ``file:line: problem``,
naming the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from building_sim.faults import ACTUATOR_KINDS, SENSOR_KINDS, Fault
from building_sim.ground_motion import GroundMotion
from building_sim.scenario import (
    ModelMismatch,
    Scenario,
    ScenarioError,
    SensorNoise,
    YamlReader,
    compose_yaml,
    load_scenario,
    read_fault,
    read_ground_motion,
)
from sil_common.model import load_model
from sil_common.parameters import ParameterError, default_parameter_file, load_parameters
from uio_bank.bank import BANK_KINDS


class SpecError(ValueError):
    """A campaign spec that cannot be run; the message names file, line and key."""


# keys a group may set (the top level is the default group)
GRID_KEYS = ('parameters', 'bank', 'scenario', 'duration_s', 'ground_motion', 'sensor_noise',
             'model_mismatch', 'faults', 'fault_free')
TOP_KEYS = ('name', 'description', 'metrics', 'groups')
METRIC_DEFAULTS = {'isolation_deadline_s': 1.0, 'probability': 0.95,
                   'delay_percentiles': (50.0, 95.0)}
DEFAULT_GROUP = 'main'
KEEP = 'scenario'           # ground_motion / faults: keep the base scenario's own

GROUND_FIELDS = tuple(f.name for f in dataclasses.fields(GroundMotion))
FAULT_FIELDS = tuple(f.name for f in dataclasses.fields(Fault))
# columns naming files: left out of the run id (their content hash stands for them)
PATH_COLUMNS = ('parameters', 'ground_motion_file')


@dataclass(frozen=True)
class Campaign:
    """An expanded spec: its runs (flat mappings, ``run_id`` first) and summary metrics."""

    name: str
    description: str
    source: str
    runs: tuple[dict[str, Any], ...]
    metrics: dict[str, Any]


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def parameter_set_sha256(path: str | Path | None) -> str:
    """SHA-256 of a parameter file (None: the shipped one) and of the calibration files it
    names, so a recalibration changes the run ids (and a worker with other constants is
    refused)."""
    from fdi_supervisor.calibration import find_calibration_file
    file = Path(path) if path else default_parameter_file()
    digest = hashlib.sha256(file.read_bytes())
    params = load_parameters(file)
    prefix = 'supervisor.calibration_files.'
    for key in sorted(k for k in params if k.startswith(prefix)):
        try:
            digest.update(find_calibration_file(str(params[key]), [file.parent]).read_bytes())
        except ParameterError:
            digest.update(b'missing')     # refused by the supervisor of the runs themselves
    return digest.hexdigest()


def run_id(run: Mapping[str, Any]) -> str:
    """Stable id of a run: hash of its parameters (files by content, not by path)."""
    content = {k: v for k, v in run.items() if k != 'run_id' and k not in PATH_COLUMNS}
    text = json.dumps(content, sort_keys=True, separators=(',', ':'), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def scenario_of(run: Mapping[str, Any]) -> Scenario:
    """The Scenario a run spec describes (what the engine simulates)."""
    ground = GroundMotion(**{f: run[f'ground_motion_{f}'] for f in GROUND_FIELDS})
    faults = ()
    if run['fault_component'] is not None:
        defaults = {f.name: f.default for f in dataclasses.fields(Fault)}
        values = {f: run[f'fault_{f}'] if run[f'fault_{f}'] is not None else defaults[f]
                  for f in FAULT_FIELDS}
        faults = (Fault(**values),)
    return Scenario(duration_s=run['duration_s'], ground_motion=ground,
                    sensor_noise=SensorNoise(run['noise_std_m_s'], run['noise_seed']),
                    model_mismatch=ModelMismatch(run['stiffness_scale'], run['damping_scale']),
                    faults=faults, name=run['scenario'])


def shipped_specs() -> list[str]:
    """Names of the specs installed with the package (``campaign/specs/*.yaml``)."""
    folder = resources.files('fdi_evaluation') / 'campaign' / 'specs'
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith('.yaml'))


def spec_path(name_or_path: str | Path) -> Path:
    """A spec file as given, or the shipped spec of that name (``quick``, ``quick.yaml``)."""
    path = Path(name_or_path)
    if path.exists():
        return path
    shipped = resources.files('fdi_evaluation') / 'campaign' / 'specs' / \
        (path.name if path.suffix == '.yaml' else f'{path.name}.yaml')
    if len(path.parts) == 1 and shipped.is_file():
        return Path(str(shipped))
    raise SpecError(f'{name_or_path}: no such file and no shipped spec of that name '
                    f'(shipped: {", ".join(shipped_specs())})')


def load_spec(path: str | Path) -> Campaign:
    """Read, validate and expand a campaign spec file (or a shipped spec by name)."""
    path = spec_path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise SpecError(f'{path}: cannot read campaign spec ({error.strerror})') from None
    except UnicodeDecodeError as error:
        raise SpecError(f'{path}: not a text (UTF-8) file: byte {error.start}') from None
    return parse_spec(text, str(path), path.parent)


def parse_spec(text: str, source: str = '<spec>', base_dir: Path | None = None) -> Campaign:
    """Validate and expand a spec's text; relative files are relative to ``base_dir``."""
    root = compose_yaml(text, source, SpecError)
    if root is None:
        raise SpecError(f'{source}: empty campaign spec')
    try:
        return _Expander(YamlReader(source), Path('.') if base_dir is None else base_dir,
                         source).campaign(root)
    except ScenarioError as error:       # the reader's errors already name file:line: key
        raise SpecError(str(error)) from None


def _values(node: yaml.Node) -> list[yaml.Node]:
    """A value or a list of values, as the list of their nodes."""
    return list(node.value) if isinstance(node, yaml.SequenceNode) else [node]


def _mapping_node(pairs: list[tuple[yaml.Node, yaml.Node]], like: yaml.Node) -> yaml.Node:
    return yaml.MappingNode('tag:yaml.org,2002:map', pairs, like.start_mark, like.end_mark)


def _combinations(reader: YamlReader, node: yaml.Node, what: str
                  ) -> Iterator[list[tuple[yaml.Node, yaml.Node]]]:
    """Every combination of a mapping whose values may be lists, as (key, value) nodes."""
    if not isinstance(node, yaml.MappingNode):
        raise reader.error(node, f'{what} must be a mapping')
    keys = [key for key, _ in node.value]
    choices = []
    for key, value in node.value:
        items = _values(value)
        if not items:
            raise reader.error(value, f'{what}.{key.value}: empty list')
        seen = set()
        for item in items:
            if isinstance(item, yaml.ScalarNode):
                if item.value in seen:
                    raise reader.error(item, f'{what}.{key.value}: {item.value} is listed '
                                       'twice')
                seen.add(item.value)
        choices.append(items)
    for combination in itertools.product(*choices):
        yield list(zip(keys, combination, strict=True))


class _Expander:
    def __init__(self, reader: YamlReader, base_dir: Path, source: str):
        self.reader = reader
        self.base_dir = base_dir
        self.source = source

    def campaign(self, root: yaml.Node) -> Campaign:
        r = self.reader
        top = r.mapping(root, 'spec', optional=TOP_KEYS + GRID_KEYS)
        name = r.string(top['name'], 'name') if 'name' in top else Path(self.source).stem
        description = r.string(top['description'], 'description') \
            if 'description' in top else ''
        metrics = self.metrics(top['metrics']) if 'metrics' in top else dict(METRIC_DEFAULTS)
        defaults = {key: top[key] for key in GRID_KEYS if key in top}
        runs: list[dict[str, Any]] = []
        if 'groups' in top:
            node = top['groups']
            if not isinstance(node, yaml.SequenceNode) or not node.value:
                raise r.error(node, 'groups must be a non-empty list of mappings')
            names = set()
            for number, item in enumerate(node.value, start=1):
                where = f'groups[{number}]'
                group = r.mapping(item, where, required=('name',), optional=GRID_KEYS)
                group_name = r.string(group['name'], f'{where}.name')
                if group_name in names:
                    raise r.error(group['name'], f'{where}.name: {group_name!r} is used twice')
                names.add(group_name)
                settings = defaults | {k: v for k, v in group.items() if k != 'name'}
                runs += self.group(group_name, settings, f'{where}.', item)
        else:
            runs = self.group(DEFAULT_GROUP, defaults, '', root)
        seen: dict[str, dict[str, Any]] = {}
        for run in runs:
            if run['run_id'] in seen:
                raise SpecError(f'{self.source}: the run {_describe(run)} is planned twice '
                                '(two fault grids or groups overlap)')
            seen[run['run_id']] = run
        return Campaign(name, description, self.source, tuple(runs), metrics)

    def metrics(self, node: yaml.Node) -> dict[str, Any]:
        r = self.reader
        entries = r.mapping(node, 'metrics', optional=tuple(METRIC_DEFAULTS))
        metrics = dict(METRIC_DEFAULTS)
        if 'isolation_deadline_s' in entries:
            metrics['isolation_deadline_s'] = r.number(entries['isolation_deadline_s'],
                                                       'metrics.isolation_deadline_s',
                                                       positive=True)
        if 'probability' in entries:
            value = r.number(entries['probability'], 'metrics.probability', positive=True)
            if value > 1:
                raise r.error(entries['probability'], 'metrics.probability is in (0, 1]')
            metrics['probability'] = value
        if 'delay_percentiles' in entries:
            percentiles = []
            for item in _values(entries['delay_percentiles']):
                value = r.number(item, 'metrics.delay_percentiles', non_negative=True)
                if value > 100:
                    raise r.error(item, 'metrics.delay_percentiles are in [0, 100]')
                percentiles.append(value)
            metrics['delay_percentiles'] = tuple(percentiles)
        metrics['delay_percentiles'] = list(metrics['delay_percentiles'])
        return metrics

    # -- one group ------------------------------------------------------------------------

    def group(self, name: str, settings: Mapping[str, yaml.Node], where: str,
              node: yaml.Node) -> list[dict[str, Any]]:
        r = self.reader
        if 'scenario' not in settings:
            raise r.error(node, f'{where or "spec "}is missing \'scenario\' (shipped name(s) '
                          'or scenario file(s))')
        parameters, params_sha, params = self.parameters(settings.get('parameters'), where)
        model, _ = load_model(params)
        n_stories, n_dampers = model.n_stories, model.n_dampers
        components = ([f'sensor_{j}' for j in range(1, n_stories + 1)]
                      + [f'actuator_{i}' for i in range(1, n_dampers + 1)])
        banks = [r.choice(item, f'{where}bank', BANK_KINDS)
                 for item in self.unique(settings, 'bank', where)] \
            if 'bank' in settings else [params['uio.bank']]
        duration = r.number(settings['duration_s'], f'{where}duration_s', positive=True) \
            if 'duration_s' in settings else None
        scenarios = [self.scenario(item, where, n_stories, n_dampers)
                     for item in self.unique(settings, 'scenario', where)]
        motions = self.ground_motions(settings.get('ground_motion'), where)
        noise_std, seeds = self.sensor_noise(settings.get('sensor_noise'), where)
        stiffness, damping = self.mismatch(settings.get('model_mismatch'), where)
        faults_node = settings.get('faults')
        keep_faults = faults_node is not None and isinstance(faults_node, yaml.ScalarNode) \
            and faults_node.value == KEEP
        if 'fault_free' in settings:
            fault_free = self.boolean(settings['fault_free'], f'{where}fault_free')
        else:
            fault_free = faults_node is None
        runs = []
        for bank, (base_name, base) in itertools.product(banks, scenarios):
            run_duration = base.duration_s if duration is None else duration
            if keep_faults:
                if len(base.faults) > 1:
                    raise r.error(faults_node, f'{where}faults: scenario {base_name} has '
                                  f'{len(base.faults)} faults; a campaign run scores one')
                if base.faults and base.faults[0].start_s >= run_duration:
                    raise r.error(settings['duration_s'], f'{where}duration_s = '
                                  f'{run_duration:g} ends before the fault of {base_name} '
                                  f'starts ({base.faults[0].start_s:g} s)')
                faults = list(base.faults[:1]) or [None]
            else:
                faults = self.faults(faults_node, where, components, run_duration) \
                    if faults_node is not None else []
            if fault_free and None not in faults:
                faults = [None] + faults
            for motion, std, seed, k_scale, c_scale, fault in itertools.product(
                    motions, noise_std, seeds, stiffness, damping, faults):
                runs.append(self.run(
                    group=name, scenario=base_name, bank=bank, parameters=parameters,
                    parameters_sha256=params_sha, duration_s=run_duration,
                    ground=base.ground_motion if motion is None else motion,
                    noise_std_m_s=base.sensor_noise.std_m_s if std is None else std,
                    noise_seed=base.sensor_noise.seed if seed is None else seed,
                    stiffness_scale=base.model_mismatch.stiffness_scale
                    if k_scale is None else k_scale,
                    damping_scale=base.model_mismatch.damping_scale
                    if c_scale is None else c_scale, fault=fault))
        if not runs:
            raise r.error(node, f'{where or "spec "}plans no run: give faults, or '
                          'fault_free: true')
        return runs

    @staticmethod
    def run(group: str, scenario: str, bank: str, parameters: str, parameters_sha256: str,
            duration_s: float, ground: GroundMotion, noise_std_m_s: float, noise_seed: int,
            stiffness_scale: float, damping_scale: float, fault: Fault | None
            ) -> dict[str, Any]:
        run: dict[str, Any] = {'run_id': '', 'group': group, 'scenario': scenario,
                               'bank': bank, 'parameters': parameters,
                               'parameters_sha256': parameters_sha256,
                               'duration_s': float(duration_s)}
        for f in GROUND_FIELDS:
            value = getattr(ground, f)
            run[f'ground_motion_{f}'] = float(value) if isinstance(value, int) else value
        run['ground_motion_sha256'] = file_sha256(ground.file) if ground.kind == 'csv' else ''
        run |= {'noise_std_m_s': float(noise_std_m_s), 'noise_seed': int(noise_seed),
                'stiffness_scale': float(stiffness_scale),
                'damping_scale': float(damping_scale)}
        for f in FAULT_FIELDS:
            value = None if fault is None else getattr(fault, f)
            if f == 'magnitude' and fault is not None and fault.kind == 'stuck':
                value = None          # a stuck fault has no size
            run[f'fault_{f}'] = value
        run['run_id'] = run_id(run)
        return run

    # -- values ---------------------------------------------------------------------------

    def unique(self, settings: Mapping[str, yaml.Node], key: str, where: str
               ) -> list[yaml.Node]:
        items = _values(settings[key])
        if not items:
            raise self.reader.error(settings[key], f'{where}{key}: empty list')
        seen = set()
        for item in items:
            value = self.reader.string(item, f'{where}{key}')
            if value in seen:
                raise self.reader.error(item, f'{where}{key}: {value} is listed twice')
            seen.add(value)
        return items

    def boolean(self, node: yaml.Node, what: str) -> bool:
        if not isinstance(node, yaml.ScalarNode) or node.value not in ('true', 'false'):
            raise self.reader.error(node, f'{what} must be true or false')
        return node.value == 'true'

    def path(self, value: str) -> Path:
        path = Path(value)
        return path if path.is_absolute() else self.base_dir / path

    def parameters(self, node: yaml.Node | None, where: str
                   ) -> tuple[str, str, dict[str, Any]]:
        """(absolute path or '' for the shipped file, its SHA-256, the parameters)."""
        if node is None:
            return '', parameter_set_sha256(None), load_parameters()
        file = self.path(self.reader.string(node, f'{where}parameters')).resolve()
        try:
            params = load_parameters(file)
            return str(file), parameter_set_sha256(file), params
        except (ParameterError, OSError) as error:
            raise self.reader.error(node, f'{where}parameters: {error}') from None

    def scenario(self, node: yaml.Node, where: str, n_stories: int, n_dampers: int
                 ) -> tuple[str, Scenario]:
        value = self.reader.string(node, f'{where}scenario')
        local = self.path(value)
        target = local if local.suffix in ('.yaml', '.yml') or local.exists() else value
        try:
            scenario = load_scenario(target, n_stories, n_dampers)
        except ScenarioError as error:
            raise self.reader.error(node, f'{where}scenario: {error}') from None
        return value, scenario

    def ground_motions(self, node: yaml.Node | None, where: str) -> list[GroundMotion | None]:
        """The motions to run; None keeps the base scenario's."""
        if node is None:
            return [None]
        motions: list[GroundMotion | None] = []
        for item in _values(node):
            if isinstance(item, yaml.ScalarNode) and item.value == KEEP:
                motions.append(None)
                continue
            for pairs in _combinations(self.reader, item, f'{where}ground_motion'):
                motion = read_ground_motion(self.reader, _mapping_node(pairs, item),
                                            self.base_dir)
                if motion in motions:
                    raise self.reader.error(item, f'{where}ground_motion: {motion} is listed '
                                            'twice')
                motions.append(motion)
        if not motions:
            raise self.reader.error(node, f'{where}ground_motion: empty list')
        return motions

    def sensor_noise(self, node: yaml.Node | None, where: str
                     ) -> tuple[list[float | None], list[int | None]]:
        if node is None:
            return [None], [None]
        r = self.reader
        entries = r.mapping(node, f'{where}sensor_noise', optional=('std_m_s', 'seed'))
        std: list[float | None] = [None]
        seeds: list[int | None] = [None]
        if 'std_m_s' in entries:
            std = [r.number(item, f'{where}sensor_noise.std_m_s', non_negative=True)
                   for item in self.distinct(entries['std_m_s'], f'{where}sensor_noise.std_m_s')]
        if 'seed' in entries:
            seed_node = entries['seed']
            what = f'{where}sensor_noise.seed'
            if isinstance(seed_node, yaml.MappingNode):
                span = r.mapping(seed_node, what, required=('first', 'count'))
                first, count = r.integer(span['first'], f'{what}.first'), \
                    r.integer(span['count'], f'{what}.count')
                if count < 1:
                    raise r.error(span['count'], f'{what}.count must be at least 1')
                seeds = list(range(first, first + count))
            else:
                seeds = [r.integer(item, what) for item in self.distinct(seed_node, what)]
        return std, seeds

    def mismatch(self, node: yaml.Node | None, where: str
                 ) -> tuple[list[float | None], list[float | None]]:
        if node is None:
            return [None], [None]
        r = self.reader
        entries = r.mapping(node, f'{where}model_mismatch',
                            optional=('stiffness_scale', 'damping_scale'))
        scales: dict[str, list[float | None]] = {}
        for key in ('stiffness_scale', 'damping_scale'):
            what = f'{where}model_mismatch.{key}'
            scales[key] = [r.number(item, what, positive=True)
                           for item in self.distinct(entries[key], what)] \
                if key in entries else [None]
        return scales['stiffness_scale'], scales['damping_scale']

    def distinct(self, node: yaml.Node, what: str) -> list[yaml.Node]:
        items = _values(node)
        if not items:
            raise self.reader.error(node, f'{what}: empty list')
        seen = set()
        for item in items:
            if isinstance(item, yaml.ScalarNode):
                if item.value in seen:
                    raise self.reader.error(item, f'{what}: {item.value} is listed twice')
                seen.add(item.value)
        return items

    def faults(self, node: yaml.Node, where: str, components: list[str],
               duration_s: float) -> list[Fault]:
        r = self.reader
        if not isinstance(node, yaml.SequenceNode):
            raise r.error(node, f'{where}faults must be a list of fault grids, or '
                          f'{KEEP!r} (the scenario\'s own fault)')
        shorthand = {'sensors': [c for c in components if c.startswith('sensor')],
                     'actuators': [c for c in components if c.startswith('actuator')],
                     'all': components}
        faults: list[Fault] = []
        for number, item in enumerate(node.value, start=1):
            what = f'{where}faults[{number}]'
            if not isinstance(item, yaml.MappingNode):
                raise r.error(item, f'{what} must be a mapping')
            pairs = []
            for key, value in item.value:     # expand the shorthand component names
                if key.value == 'component':
                    names = []
                    for name in _values(value):
                        text = r.string(name, f'{what}.component')
                        names += [yaml.ScalarNode('tag:yaml.org,2002:str', c, name.start_mark,
                                                  name.end_mark)
                                  for c in shorthand.get(text, [text])]
                    value = yaml.SequenceNode('tag:yaml.org,2002:seq', names,
                                              value.start_mark, value.end_mark)
                pairs.append((key, value))
            grid = _mapping_node(pairs, item)
            entries = r.mapping(grid, what, required=('component', 'kind', 'start_s'),
                                optional=('magnitude', 'end_s', 'period_s', 'duty'))
            kinds = [r.string(k, f'{what}.kind') for k in _values(entries['kind'])]
            chosen = [r.string(c, f'{what}.component') for c in _values(entries['component'])]
            for kind_node, kind in zip(_values(entries['kind']), kinds, strict=True):
                fits = [c for c in chosen if kind in _kinds_of(c)]
                if not fits and kind in SENSOR_KINDS + ACTUATOR_KINDS:
                    raise r.error(kind_node, f'{what}.kind: {kind!r} fits none of the '
                                  f'components {", ".join(chosen)}')
            grid_faults: list[Fault] = []
            for combination in _combinations(r, grid, what):
                values = {key.value: value.value for key, value in combination
                          if isinstance(value, yaml.ScalarNode)}
                if values.get('kind') in SENSOR_KINDS + ACTUATOR_KINDS and \
                        values.get('component') in components and \
                        values['kind'] not in _kinds_of(values['component']):
                    continue          # e.g. bias x actuator in a grid of both
                if values.get('kind') == 'stuck':  # a stuck fault has no size: run it once
                    combination = [(k, v) for k, v in combination if k.value != 'magnitude']
                fault = read_fault(r, _mapping_node(combination, item), what, components,
                                   duration_s)
                if fault not in grid_faults:
                    grid_faults.append(fault)
            faults += grid_faults
        return faults


def _kinds_of(component: str) -> tuple[str, ...]:
    return SENSOR_KINDS if component.startswith('sensor') else ACTUATOR_KINDS


def _describe(run: Mapping[str, Any]) -> str:
    fault = 'no fault' if run['fault_component'] is None else \
        f'{run["fault_component"]} {run["fault_kind"]} {run["fault_magnitude"]} at ' \
        f'{run["fault_start_s"]} s'
    return f'{run["group"]}/{run["scenario"]}/{run["bank"]} ({fault})'
