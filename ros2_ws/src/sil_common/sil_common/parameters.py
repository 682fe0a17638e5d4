"""The one parameter file of the SIL graph, read without ROS.

Nodes get the same values from ``--ros-args --params-file`` (ROS flattens nested keys to
dotted names); offline code calls :func:`load_parameters`, which returns the same flat
``{'building.story_mass_kg': [...], ...}`` mapping, so one ``from_parameters`` per core
serves both.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import yaml


class ParameterError(ValueError):
    """A parameter file or value that cannot be used; the message names it."""


def default_parameter_file() -> Path:
    """Path of the shipped parameter file (the paper's values)."""
    return Path(str(resources.files('sil_common') / 'config' / 'sil_params.yaml'))


def _flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def load_parameters(path: str | Path | None = None,
                    overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Flat parameter mapping of a ROS 2 params file (``/**: ros__parameters:``).

    Values of the shipped defaults are used for keys the file lacks, then ``overrides``
    (flat dotted keys) are applied on top.
    """
    params = _read_file(default_parameter_file())
    if path is not None and Path(path) != default_parameter_file():
        params.update(_read_file(Path(path)))
    if overrides:
        params.update(overrides)
    return params


# parameters a node takes that the shared file does not hold (or holds commented out)
NODE_ONLY_PARAMETERS = frozenset({'observer', 'use_sim_time', 'start_type_description_service',
                                  'simulator.lockstep_max_lag', 'simulator.lockstep_final_topics',
                                  'hold_until_subscribers'})


def unknown_parameters(keys) -> list[str]:
    """Keys the shipped parameter file does not know: misspelt, so silently unused."""
    known = _read_file(default_parameter_file()).keys()
    return sorted(k for k in keys if k not in known and k not in NODE_ONLY_PARAMETERS
                  and not k.startswith('qos_overrides.'))


# libyaml's parser where PyYAML was built with it: the same documents, ~14x faster (the
# parameter file: 22 -> 1.6 ms; every node reads it twice at start)
_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def load_yaml(text: str) -> Any:
    """``yaml.safe_load(text)``, parsed by libyaml where available; raises yaml.YAMLError."""
    return yaml.load(text, Loader=_SAFE_LOADER)


def yaml_error(source: object, error: yaml.YAMLError) -> str:
    """``source:line: not valid YAML: problem`` in one line (PyYAML's messages take three
    to six, with a copy of the line and a caret)."""
    mark = getattr(error, 'problem_mark', None)
    where = f':{mark.line + 1}' if mark is not None else ''
    problem = getattr(error, 'problem', None) or str(error).splitlines()[0]
    return f'{source}{where}: not valid YAML: {problem}'


def _read_file(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as error:
        raise ParameterError(f'{path}: cannot read parameter file ({error.strerror})') from None
    try:
        document = load_yaml(text)
    except yaml.YAMLError as error:
        raise ParameterError(yaml_error(path, error)) from None
    if not isinstance(document, Mapping):
        raise ParameterError(f'{path}: expected a mapping of node names to ros__parameters')
    flat: dict[str, Any] = {}
    for node_name, section in document.items():
        if not isinstance(section, Mapping) or 'ros__parameters' not in section:
            raise ParameterError(f'{path}: section {node_name!r} has no ros__parameters')
        flat.update(_flatten(section['ros__parameters']))
    return flat


def get_float(params: Mapping[str, Any], key: str) -> float:
    """``params[key]`` as a finite float, or a :class:`ParameterError` naming the key."""
    value = _require(params, key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f'parameter {key}: expected a number, got {value!r}')
    if value != value or value in (float('inf'), float('-inf')):
        raise ParameterError(f'parameter {key}: must be finite, got {value!r}')
    return float(value)


def get_float_list(params: Mapping[str, Any], key: str) -> list[float]:
    """``params[key]`` as a list of finite floats."""
    value = _require(params, key)
    if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
        raise ParameterError(f'parameter {key}: expected a list of numbers, got {value!r}')
    return [get_float({key: item}, key) for item in value]


def get_str(params: Mapping[str, Any], key: str, choices: tuple[str, ...] | None = None) -> str:
    value = _require(params, key)
    if not isinstance(value, str):
        raise ParameterError(f'parameter {key}: expected a string, got {value!r}')
    if choices is not None and value not in choices:
        raise ParameterError(f'parameter {key}: {value!r} is not one of {", ".join(choices)}')
    return value


def get_bool(params: Mapping[str, Any], key: str, default: bool = False) -> bool:
    """``params[key]`` as true or false (``default`` when the file lacks it)."""
    value = params.get(key, default)
    if not isinstance(value, bool):
        raise ParameterError(f'parameter {key}: expected true or false, got {value!r}')
    return value


# the switch of the compiled (numba) twins of the per-sample cores (docs/performance.md)
COMPILED_CORES = 'compiled_cores'


def compiled_cores(params: Mapping[str, Any]) -> bool:
    """Whether the cores run their compiled twins (``compiled_cores``, default false)."""
    return get_bool(params, COMPILED_CORES)


def import_compiled(module: str):
    """The module of a core's compiled twins, imported only when asked for (numba costs a
    process ~1.5 s to import); without numba a :class:`ParameterError` in one line."""
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise ParameterError(f'parameter {COMPILED_CORES}: needs numba (pip install numba): '
                             f'{error}') from None


def _require(params: Mapping[str, Any], key: str) -> Any:
    if key not in params:
        raise ParameterError(f'parameter {key} is missing')
    return params[key]
