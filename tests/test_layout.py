"""The package layout: dependencies point down the data flow, never up or in a circle.

Every import statement of every module (top level and inside functions: a lazy import
is an import) is read from the source with ``ast``; first-party imports must follow
ALLOWED, the cores must not import rclpy, and each package.xml declares exactly the
first-party packages its code imports (no dependency that exists only to hide a cycle).
"""

from __future__ import annotations

import ast
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / 'ros2_ws' / 'src'
# what each package may import, below it in the data flow
ALLOWED = {
    'sil_common': set(),
    'building_sim': {'sil_common'},
    # building_sim: the control loop process holds the simulator node (below: that module only)
    'lqr_controller': {'sil_common', 'building_sim'},
    'uio_bank': {'sil_common'},
    'fdi_supervisor': {'sil_common', 'uio_bank'},
    'sil_bag': {'sil_common'},
    'fdi_evaluation': {'sil_common', 'building_sim', 'lqr_controller', 'uio_bank',
                       'fdi_supervisor', 'sil_bag'},
}
# a package allowed only in some modules of the importer: (importer, imported) -> modules
ONLY_IN = {('lqr_controller', 'building_sim'): {'lqr_controller.nodes.control_loop'}}
# modules that may import rclpy: node shells, and the ROS part of the shared package
ROS_MODULES = ('nodes', 'ros', 'ros_diagnostics')


def modules(package: str) -> dict[str, Path]:
    root = SRC / package / package
    return {'.'.join((package, *p.relative_to(root).with_suffix('').parts)): p
            for p in root.rglob('*.py')}


def imports_of(path: Path) -> set[str]:
    """Fully qualified names of every module ``path`` imports."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f'{node.module}.{alias.name}' for alias in node.names)
    return names


def test_every_package_is_in_the_table():
    assert {p.name for p in SRC.iterdir() if (p / 'package.xml').exists()} == set(ALLOWED)


@pytest.mark.parametrize('package', sorted(ALLOWED))
def test_imports_point_down_the_data_flow(package):
    wrong = []
    for module, path in modules(package).items():
        for name in imports_of(path):
            top = name.split('.')[0]
            if top in ALLOWED and top != package and top not in ALLOWED[package]:
                wrong.append(f'{module} imports {name}')
            elif module not in ONLY_IN.get((package, top), {module}):
                wrong.append(f'{module} imports {name} (only {ONLY_IN[package, top]} may)')
    assert wrong == []


@pytest.mark.parametrize('package', sorted(ALLOWED))
def test_cores_do_not_import_rclpy(package):
    wrong = [module for module, path in modules(package).items()
             if module.split('.')[1] not in ROS_MODULES
             and any(n.split('.')[0] == 'rclpy' for n in imports_of(path))]
    assert wrong == []


@pytest.mark.parametrize('package', sorted(ALLOWED))
def test_package_xml_declares_what_the_code_imports(package):
    declared = {e.text for e in ET.parse(SRC / package / 'package.xml').getroot()
                if e.tag in ('depend', 'exec_depend')}
    imported = {name.split('.')[0] for path in modules(package).values()
                for name in imports_of(path)} & set(ALLOWED)
    assert declared & set(ALLOWED) == imported - {package}


def test_no_import_cycle_between_modules():
    graph = {}
    every = {m: p for package in ALLOWED for m, p in modules(package).items()}
    for module, path in every.items():
        graph[module] = {n for n in imports_of(path) if n in every and n != module}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(module: str, trail: list[str]) -> None:
        state[module] = 1
        for target in sorted(graph[module]):
            if state.get(target) == 1:
                cycle.extend(trail + [module, target])
            elif target not in state:
                visit(target, trail + [module])
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [])
    assert cycle == []


def test_the_checks_see_an_upward_import(tmp_path):
    """The walker finds a lazy import inside a function (what hid the old cycle)."""
    path = tmp_path / 'lazy.py'
    path.write_text('def f():\n    from lqr_controller.lqr import LqrController\n')
    assert 'lqr_controller.lqr' in imports_of(path)
