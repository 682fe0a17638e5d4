"""Every per-sample stream of every shipped scenario is byte-identical to the recorded
fingerprints (tests/golden_streams.py): refactoring must not change a number."""

import json

import pytest
from golden_streams import GOLDEN_FILE, SCENARIOS, fingerprints


@pytest.mark.parametrize('scenario', SCENARIOS)
def test_streams_are_byte_identical_to_the_golden_run(scenario):
    golden = json.loads(GOLDEN_FILE.read_text())[scenario]
    now = fingerprints(scenario)
    assert sorted(now) == sorted(golden)
    changed = [name for name in golden if now[name] != golden[name]]
    assert changed == [], f'{scenario}: streams changed: {changed}'
