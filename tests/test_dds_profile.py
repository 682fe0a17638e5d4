"""The shipped Fast DDS profile's per-sample settings do what they are there for: a reliable
writer publishing at 1 kHz to a reader in another process wakes Fast DDS's threads far
less often than with Fast DDS's defaults for those two settings (the writers' NACK
suppression, 0 ms: a timer per reader that fires at every sample; the readers' heartbeat
response, 5 ms: an acknowledgement 200 times a second). Both profiles run in the same
test, so the count is shown to see what it is meant to see. The figures come from
benchmarks/bench_dds_wakeups.py (docs/performance.md "Fewer wake-ups of Fast DDS's
threads"); they are counts of wake-ups, not times."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / 'benchmarks' / 'bench_dds_wakeups.py'


def test_the_profile_cuts_the_wakeups_of_a_1_khz_writer():
    result = subprocess.run([sys.executable, str(BENCH), '--seconds', '2', '--rounds', '1',
                             '--json'], capture_output=True, text=True, timeout=240,
                            env=dict(os.environ))
    assert result.returncode == 0, result.stderr[-2000:]
    rows = {row['label']: row for row in json.loads(result.stdout.strip().splitlines()[-1])}
    shipped, defaults = rows['shipped profile'], rows['Fast DDS per-sample defaults']
    # the writer's timed-event thread: about once per sample with Fast DDS's NACK
    # suppression of 0 ms (measured 1.1), once per 20 ms of it with the profile (0.11)
    assert defaults['writer']['dds.ev wake-ups'] > 0.6, defaults
    assert shipped['writer']['dds.ev wake-ups'] < 0.3, shipped
    # the writer's reception thread, woken by the reader's acknowledgements: 0.17 per
    # sample at a 5 ms heartbeat response (one per 5 ms), 0.05 at 20 ms; under load
    # (a fresh-clone CI at load 4.9) 0.169 against 0.085, so the margin is 1.5x, not 2x:
    # a profile that did not apply would give about the same count as the defaults
    assert (shipped['writer']['dds.shm wake-ups'] * 1.5
            < defaults['writer']['dds.shm wake-ups']), (shipped, defaults)
    # the reader's event thread, which sends those acknowledgements
    assert (shipped['readers'][0]['dds.ev wake-ups'] * 2
            < defaults['readers'][0]['dds.ev wake-ups']), (shipped, defaults)
