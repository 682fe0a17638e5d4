"""Fingerprints of every per-sample stream of the shipped scenarios (offline chain).

The offline chain is bit-identical to the lockstep graph (tested elsewhere), so these
fingerprints pin the numbers a refactoring must not change. ``python tests/golden_streams.py
--write`` records them in ``tests/data/golden_streams.json``; ``test_fast_chain.py``
recomputes and compares them stream by stream. Both run with the BLAS kernels pinned
(sil_common.blas.pin_blas_kernels): OpenBLAS's own choice by CPU changed these bits from
one machine to another.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from sil_common.blas import pin_blas_kernels

pin_blas_kernels()     # before numpy loads: the bits of every machine with AVX2 (conftest too)

import numpy as np  # noqa: E402

GOLDEN_FILE = Path(__file__).parent / 'data' / 'golden_streams.json'
SCENARIOS = ('fault_free', 'paper_sensor_fault', 'paper_actuator_fault', 'paper_sinusoid',
             'elcentro', 'elcentro_sensor_fault', 'elcentro_actuator_fault')


def _digest(array) -> str:
    array = np.ascontiguousarray(array)
    return hashlib.sha256(str(array.dtype).encode() + str(array.shape).encode()
                          + array.tobytes()).hexdigest()


def fingerprints(scenario_name: str) -> dict[str, str]:
    """stream name -> sha256 of its bytes, for one shipped scenario."""
    from evaluation_api import closed_loop_streams
    streams = closed_loop_streams(scenario_name)
    return {name: _digest(value) for name, value in streams.items()}


def main() -> int:
    if sys.argv[1:] != ['--write']:
        print('usage: python tests/golden_streams.py --write', file=sys.stderr)
        return 2
    golden = {name: fingerprints(name) for name in SCENARIOS}
    GOLDEN_FILE.write_text(json.dumps(golden, indent=1, sort_keys=True) + '\n')
    print(f'wrote {GOLDEN_FILE}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
