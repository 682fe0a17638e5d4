"""Scenario files: duration, ground motion, sensor noise, model mismatch and faults.

A scenario is a YAML file (see ``building_sim/scenarios/*.yaml`` for the shipped ones)::

    description: sensor 1 bias of 4 m/s at 13.33 s (paper, scenario 1)
    duration_s: 20.0
    ground_motion: {kind: elcentro, peak_m_s2: 1.0}
    sensor_noise: {std_m_s: 1.0e-4, seed: 1}      # load_cell_std_N: 50.0 with MR dampers
    model_mismatch: {stiffness_scale: 1.0, damping_scale: 1.0}
    faults:
      - {component: sensor_1, kind: bias, start_s: 13.33, magnitude: 4.0}

Fault components are ``sensor_j``, ``actuator_i`` (damper i) and ``load_cell_i`` (the load
cell of damper i, MR dampers only); their kinds are listed in ``building_sim.faults``.

A malformed file fails at load time with ``ScenarioError`` naming the file, the line and
the problem (unknown key, unknown component, negative time, wrong type, a value beyond its
physical bound: :data:`LIMITS`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from building_sim.faults import KINDS, MR_KINDS, NO_MAGNITUDE_KINDS, Fault
from building_sim.ground_motion import GroundMotion, read_record_csv
from sil_common.parameters import yaml_error


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names file, line and problem."""


# Physical bounds of the scenario schema: |value| <= limit. Far above anything a building
# test means (the shipped scenarios use at most 40 s, 0.5 MN, 4 m/s), far below what could
# overflow float64 in the supervisor (squares and window sums of 1e8 N stay near 1e20).
# (limit, unit, what it is)
LIMITS = {
    'duration_s': (3600.0, 's', 'one hour of 1 kHz samples'),
    'time_s': (3600.0, 's', 'no later than the longest run'),
    'frequency_hz': (100.0, 'Hz', 'the structural band, well below the 500 Hz Nyquist rate'),
    'ground_acceleration_m_s2': (100.0, 'm/s^2', 'about 10 g'),
    'ground_displacement_m': (10.0, 'm', 'ground displacement'),
    'velocity_m_s': (100.0, 'm/s', 'inter-story velocity'),
    'velocity_rate_m_s2': (100.0, 'm/s per s', 'sensor drift rate'),
    'gain': (100.0, '', 'sensor gain'),
    'force_N': (1.0e8, 'N', '100 MN, 200 times the largest damper fault of the paper'),
    'force_rate_N_s': (1.0e8, 'N per s', 'load-cell drift rate'),
    'voltage_V': (100.0, 'V', 'damper command voltage'),
    'scale': (100.0, '', 'model mismatch scale'),
    'seed': (2**32 - 1, '', 'the largest seed numpy takes'),
}
# which bound each key (or fault kind's magnitude) has
_KEY_LIMITS = {'duration_s': 'duration_s', 'start_s': 'time_s', 'end_s': 'time_s',
               'period_s': 'time_s', 'frequency_hz': 'frequency_hz',
               'peak_m_s2': 'ground_acceleration_m_s2', 'std_m_s': 'velocity_m_s',
               'stiffness_scale': 'scale', 'damping_scale': 'scale'}
_MAGNITUDE_LIMITS = {'bias': 'velocity_m_s', 'intermittent': 'velocity_m_s',
                     'drift': 'velocity_rate_m_s2', 'gain': 'gain', 'additive': 'force_N',
                     'stuck_voltage': 'voltage_V'}
# a load cell takes the sensor kinds, in newtons
_LOAD_CELL_LIMITS = {'bias': 'force_N', 'intermittent': 'force_N', 'drift': 'force_rate_N_s',
                     'gain': 'gain'}


@dataclass(frozen=True)
class SensorNoise:
    std_m_s: float = 0.0           # white Gaussian noise on every velocity sensor (m/s)
    seed: int = 0
    load_cell_std_N: float = 0.0   # white Gaussian noise on every load cell (N), MR only


@dataclass(frozen=True)
class ModelMismatch:
    """Scales of K and C applied to the simulated plant only (the monitor keeps nominal)."""

    stiffness_scale: float = 1.0
    damping_scale: float = 1.0


@dataclass(frozen=True)
class Scenario:
    duration_s: float
    ground_motion: GroundMotion = field(default_factory=GroundMotion)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    model_mismatch: ModelMismatch = field(default_factory=ModelMismatch)
    faults: tuple[Fault, ...] = ()
    description: str = ''
    name: str = ''

    @property
    def needs_mr_dampers(self) -> bool:
        """Whether a fault exists only with MR dampers (``building.actuator: mr``)."""
        return any(f.target == 'load_cell' or f.kind in MR_KINDS for f in self.faults)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (e.g. ``faults=(...)``, ``duration_s=5``)."""
        return dataclasses.replace(self, **changes)


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    folder = resources.files('building_sim') / 'scenarios'
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith('.yaml'))


def scenario_path(name_or_path: str | Path) -> Path:
    """A file path as given, or the shipped scenario of that name."""
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.exists():
        return path
    shipped = resources.files('building_sim') / 'scenarios' / f'{name_or_path}.yaml'
    if not shipped.is_file():
        raise ScenarioError(f'{name_or_path}: no such file and no shipped scenario of that '
                            f'name (shipped: {", ".join(shipped_scenarios())})')
    return Path(str(shipped))


def load_scenario(name_or_path: str | Path, n_stories: int = 3, n_dampers: int = 3) -> Scenario:
    """Read and validate a scenario file (or a shipped scenario by name)."""
    path = scenario_path(name_or_path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ScenarioError(f'{path}: cannot read scenario ({error.strerror})') from None
    except UnicodeDecodeError as error:
        raise ScenarioError(f'{path}: not a text (UTF-8) file: byte {error.start} is '
                            f'0x{error.object[error.start]:02x}') from None
    return parse_scenario(text, str(path), n_stories, n_dampers, name=path.stem)


def compose_yaml(text: str, source: str,
                 error: type[Exception] | None = None) -> yaml.Node | None:
    """The YAML node tree of ``text`` (line numbers kept for messages); invalid YAML is
    ``error`` (default ScenarioError) saying ``source:line: not valid YAML: ...``."""
    try:
        return yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as problem:
        raise (error or ScenarioError)(yaml_error(source, problem)) from None


def parse_scenario(text: str, source: str = '<scenario>', n_stories: int = 3,
                   n_dampers: int = 3, name: str = '') -> Scenario:
    root = compose_yaml(text, source)
    reader = YamlReader(source)
    if root is None:
        raise ScenarioError(f'{source}: empty scenario file')
    top = reader.mapping(root, 'scenario', required=('duration_s',),
                         optional=('description', 'ground_motion', 'sensor_noise',
                                   'model_mismatch', 'faults'))
    duration = reader.number(top['duration_s'], 'duration_s', positive=True,
                             limit='duration_s')
    description = reader.string(top['description'], 'description') if 'description' in top else ''

    base_dir = Path(source).parent
    ground = read_ground_motion(reader, top['ground_motion'], base_dir) \
        if 'ground_motion' in top else GroundMotion()

    noise = SensorNoise()
    if 'sensor_noise' in top:
        sn = reader.mapping(top['sensor_noise'], 'sensor_noise',
                            optional=('std_m_s', 'seed', 'load_cell_std_N'))
        noise = SensorNoise(
            std_m_s=reader.number(sn['std_m_s'], 'sensor_noise.std_m_s', non_negative=True,
                                  limit='velocity_m_s') if 'std_m_s' in sn else 0.0,
            seed=reader.integer(sn['seed'], 'sensor_noise.seed', limit='seed')
            if 'seed' in sn else 0,
            load_cell_std_N=reader.number(sn['load_cell_std_N'], 'sensor_noise.load_cell_std_N',
                                          non_negative=True, limit='force_N')
            if 'load_cell_std_N' in sn else 0.0)

    mismatch = ModelMismatch()
    if 'model_mismatch' in top:
        mm = reader.mapping(top['model_mismatch'], 'model_mismatch',
                            optional=('stiffness_scale', 'damping_scale'))
        mismatch = ModelMismatch(**{key: reader.number(mm[key], f'model_mismatch.{key}',
                                                       positive=True, limit=_KEY_LIMITS[key])
                                    for key in mm})

    faults = []
    if 'faults' in top:
        node = top['faults']
        if not isinstance(node, yaml.SequenceNode):
            raise reader.error(node, 'faults must be a list')
        components = ([f'sensor_{j}' for j in range(1, n_stories + 1)]
                      + [f'actuator_{i}' for i in range(1, n_dampers + 1)]
                      + [f'load_cell_{i}' for i in range(1, n_dampers + 1)])
        for number, item in enumerate(node.value, start=1):
            faults.append(read_fault(reader, item, f'faults[{number}]', components, duration))
    return Scenario(duration_s=duration, ground_motion=ground, sensor_noise=noise,
                    model_mismatch=mismatch, faults=tuple(faults), description=description,
                    name=name)


def read_ground_motion(reader: YamlReader, node: yaml.Node, base_dir: Path) -> GroundMotion:
    """The ``ground_motion`` mapping of a scenario; a csv record's ``file`` is relative to
    ``base_dir`` (the scenario's folder) and is read here, so a bad record fails at load."""
    gm = reader.mapping(node, 'ground_motion', required=('kind',),
                        optional=('amplitude', 'amplitude_of', 'frequency_hz', 'peak_m_s2',
                                  'start_s', 'end_s', 'file', 'dt_s'))
    kind = reader.choice(gm['kind'], 'ground_motion.kind', GroundMotion.KINDS)
    values: dict[str, Any] = {'kind': kind}
    for key in ('frequency_hz', 'peak_m_s2', 'start_s', 'end_s'):
        if key in gm:
            values[key] = reader.number(gm[key], f'ground_motion.{key}', non_negative=True,
                                        limit=_KEY_LIMITS[key])
    if 'amplitude_of' in gm:
        values['amplitude_of'] = reader.choice(gm['amplitude_of'], 'ground_motion.amplitude_of',
                                               ('displacement', 'acceleration'))
    if 'amplitude' in gm:
        of = values.get('amplitude_of', GroundMotion.amplitude_of)
        values['amplitude'] = reader.number(
            gm['amplitude'], 'ground_motion.amplitude', non_negative=True,
            limit='ground_displacement_m' if of == 'displacement' else 'ground_acceleration_m_s2')
    if kind == 'sinusoid' and not {'amplitude', 'frequency_hz'} <= values.keys():
        raise reader.error(node, 'a sinusoid needs amplitude and frequency_hz')
    if values.get('frequency_hz', 1.0) <= 0:
        raise reader.error(gm['frequency_hz'], 'ground_motion.frequency_hz must be positive')
    if 'end_s' in values and values['end_s'] <= values.get('start_s', 0.0):
        raise reader.error(gm['end_s'], 'ground_motion.end_s must be after start_s')
    if (kind == 'csv') != ('file' in gm) or (kind == 'csv') != ('dt_s' in gm):
        raise reader.error(node, 'file and dt_s are for a csv record, and a csv record needs '
                           'both')
    if kind == 'csv':
        values['dt_s'] = reader.number(gm['dt_s'], 'ground_motion.dt_s', positive=True)
        values['file'] = str(base_dir / reader.string(gm['file'], 'ground_motion.file'))
        values.setdefault('peak_m_s2', None)          # no peak given: as recorded
        try:
            record = read_record_csv(values['file'])
        except ValueError as error:
            raise reader.error(gm['file'], f'ground_motion.file: {error}') from None
        if values['peak_m_s2'] is not None and not record.any():
            raise reader.error(gm['file'], 'ground_motion.file: a record of zeros cannot be '
                               'scaled to peak_m_s2')
    return GroundMotion(**values)


def read_fault(reader: YamlReader, node: yaml.Node, where: str, components: list[str],
               duration_s: float) -> Fault:
    """One entry of a scenario's ``faults`` list (``where`` names it in errors)."""
    entry = reader.mapping(node, where, required=('component', 'kind', 'start_s'),
                           optional=('magnitude', 'end_s', 'period_s', 'duty'))
    component = reader.choice(entry['component'], f'{where}.component', components)
    kinds = KINDS[component.rsplit('_', 1)[0]]
    kind = reader.choice(entry['kind'], f'{where}.kind', kinds)
    magnitude_limit = (_LOAD_CELL_LIMITS.get(kind) if component.startswith('load_cell')
                       else _MAGNITUDE_LIMITS.get(kind))
    limits = {**_KEY_LIMITS, 'duty': None, 'magnitude': magnitude_limit}
    values = {key: reader.number(entry[key], f'{where}.{key}',
                                 non_negative=key != 'magnitude', limit=limits[key])
              for key in ('start_s', 'magnitude', 'end_s', 'period_s', 'duty')
              if key in entry}
    if 'end_s' in values and values['end_s'] <= values['start_s']:
        raise reader.error(entry['end_s'], f'{where}.end_s must be after start_s')
    if kind == 'intermittent' and values.get('period_s', 1.0) <= 0:
        raise reader.error(entry['period_s'], f'{where}.period_s must be positive')
    if kind == 'intermittent' and not 0 < values.get('duty', 0.5) <= 1:
        raise reader.error(entry['duty'], f'{where}.duty is the fraction of each period '
                           'the fault is on: in (0, 1]')
    if kind not in NO_MAGNITUDE_KINDS and 'magnitude' not in values:
        # a default would inject nothing (bias 0) or zero the sensor (gain 0)
        raise reader.error(node, f'{where} ({kind}) is missing \'magnitude\'')
    if kind in ('loss_of_effectiveness', 'mr_degradation') and \
            not 0 <= values.get('magnitude', 0) <= 1:
        raise reader.error(entry['magnitude'], f'{where}.magnitude of a '
                           f'{kind.replace("_", " ")} is a fraction in [0, 1]')
    if kind == 'stuck_voltage' and values['magnitude'] < 0:
        raise reader.error(entry['magnitude'],
                           f'{where}.magnitude of a stuck voltage (V) must not be negative')
    if values['start_s'] >= duration_s:
        raise reader.error(entry['start_s'],
                           f'{where}.start_s is not before duration_s = {duration_s}')
    return Fault(component=component, kind=kind, **values)



class YamlReader:
    """Typed access to YAML nodes; every error names the source line."""

    def __init__(self, source: str):
        self.source = source

    def error(self, node: yaml.Node, problem: str) -> ScenarioError:
        return ScenarioError(f'{self.source}:{node.start_mark.line + 1}: {problem}')

    def mapping(self, node: yaml.Node, what: str, required: tuple[str, ...] = (),
                optional: tuple[str, ...] = ()) -> dict[str, yaml.Node]:
        if not isinstance(node, yaml.MappingNode):
            raise self.error(node, f'{what} must be a mapping')
        entries: dict[str, yaml.Node] = {}
        for key_node, value_node in node.value:
            key = key_node.value
            if key not in required and key not in optional:
                allowed = ', '.join(required + optional)
                raise self.error(key_node, f'unknown key {key!r} in {what} (allowed: {allowed})')
            if key in entries:
                raise self.error(key_node, f'duplicate key {key!r} in {what}')
            entries[key] = value_node
        for key in required:
            if key not in entries:
                raise self.error(node, f'{what} is missing {key!r}')
        return entries

    def _scalar(self, node: yaml.Node, what: str) -> Any:
        if not isinstance(node, yaml.ScalarNode):
            raise self.error(node, f'{what} must be a single value')
        return yaml.safe_load(node.value) if node.style is None else node.value

    def number(self, node: yaml.Node, what: str, positive: bool = False,
               non_negative: bool = False, limit: str | None = None) -> float:
        value = self._scalar(node, what)
        if isinstance(value, str) and node.style is None:
            try:            # YAML 1.1 reads 1e-4 (no dot) as text; a person means a number
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                (node.style is None and ':' in node.value):   # YAML 1.1 reads 1:30 as 90
            raise self.error(node, f'{what} must be a number, got {node.value!r}')
        value = float(value)
        if value != value or abs(value) == float('inf'):
            raise self.error(node, f'{what} must be finite')
        if positive and value <= 0:
            raise self.error(node, f'{what} must be positive, got {value:g}')
        if non_negative and value < 0:
            raise self.error(node, f'{what} must not be negative, got {value:g}')
        self._check_limit(node, what, value, limit)
        return value

    def _check_limit(self, node: yaml.Node, what: str, value: float, limit: str | None) -> None:
        if limit is None:
            return
        bound, unit, meaning = LIMITS[limit]
        if abs(value) > bound:
            shown = f'{bound:g}' if isinstance(bound, float) else str(bound)
            raise self.error(node, f'{what} = {value:g} is beyond the limit of '
                                   f'{shown}{" " + unit if unit else ""} ({meaning})')

    def integer(self, node: yaml.Node, what: str, limit: str | None = None) -> int:
        value = self._scalar(node, what)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise self.error(node, f'{what} must be a non-negative integer, got {node.value!r}')
        self._check_limit(node, what, value, limit)
        return value

    def string(self, node: yaml.Node, what: str) -> str:
        if not isinstance(node, yaml.ScalarNode):
            raise self.error(node, f'{what} must be text')
        return node.value

    def choice(self, node: yaml.Node, what: str, choices: tuple[str, ...] | list[str]) -> str:
        value = self.string(node, what)
        if value not in choices:
            raise self.error(node, f'{what}: unknown {value!r} (one of {", ".join(choices)})')
        return value
