"""What the run-script tests share (tests/test_run_scripts.py, tests/test_run_stops.py):
the scenario, a private copy of the parameter file whose path finds the run's processes in
/proc, a long run started in the background.

Two test files rather than one so that pytest-xdist (--dist loadfile) runs them on two
workers: as one file it was the suite's longest (115-135 s of test time on one worker).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from sil_common.parameters import default_parameter_file

ROOT = Path(__file__).resolve().parent.parent
RUN = ROOT / 'scripts' / 'run_sil.py'
SCENARIO = """\
description: short run with the paper's sensor fault, on sensor 2 (the robust bank does not tell
  sensor_1 from actuator_1)
duration_s: {duration}
ground_motion: {{kind: none}}
sensor_noise: {{std_m_s: 1.0e-4, seed: 21}}
faults:
  - {{component: sensor_2, kind: bias, start_s: 1.0, magnitude: 4.0}}
"""


def processes_using(marker: str) -> list[int]:
    """PIDs whose command line mentions ``marker`` (our private copy of the params file)."""
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode()
        except OSError:
            continue
        if marker in cmdline:
            found.append(int(entry.name))
    return found


def make_run_files(tmp_path: Path) -> Callable[[float], tuple[Path, Path, Path]]:
    """duration s -> (params, scenario, bag) in ``tmp_path`` (the tests' ``run_files``)."""
    params = tmp_path / 'run_params.yaml'      # a private path: finds our processes in /proc
    params.write_bytes(default_parameter_file().read_bytes())

    def make(duration: float) -> tuple[Path, Path, Path]:
        scenario = tmp_path / 'scenario.yaml'
        scenario.write_text(SCENARIO.format(duration=duration))
        return params, scenario, tmp_path / 'bag'
    return make


def start_long_run(run_files, *options: str, until: str = 'all subscribers up'
                   ) -> tuple[subprocess.Popen, Path, Path]:
    """A 60 s run script, returned once it has printed a line with ``until`` (default: its
    simulator is running): (process, params, bag)."""
    params, scenario, bag = run_files(60.0)
    run = subprocess.Popen([sys.executable, str(RUN), '--scenario', str(scenario), '--params',
                            str(params), '--bag', str(bag), *options], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    for line in run.stdout:
        if until in line:
            break
    return run, params, bag


def assert_no_process_left(params: Path) -> None:
    deadline = time.monotonic() + 5
    while processes_using(str(params)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_using(str(params)) == []
