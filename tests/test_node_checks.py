"""The per-sample helpers the nodes use instead of costlier calls: sil_common.arrays.all_finite
(against numpy's isfinite) and sil_common.ros.Throttle (against a counted clock)."""

import numpy as np
import pytest

from sil_common import ros
from sil_common.arrays import all_finite


@pytest.mark.parametrize('size', [0, 1, 3, 8, 24, 64, 65, 500])
def test_all_finite_agrees_with_numpy(size):
    rng = np.random.default_rng(size)
    for trial in range(200):
        values = rng.standard_normal(size) * 10.0 ** rng.integers(-300, 300, size)
        if size and trial % 2:           # one or two bad values somewhere, or a huge finite
            for _ in range(1 + trial % 3):
                values[rng.integers(size)] = rng.choice([np.nan, np.inf, -np.inf, 1.7e308])
        assert all_finite(values) == bool(np.isfinite(values).all())
    assert all_finite(np.zeros(size)) and all_finite(np.zeros((2, size)))
    if size:
        two_d = np.zeros((3, size))
        two_d[2, -1] = np.nan
        assert not all_finite(two_d)
        assert not all_finite(np.full(size, np.inf)[::-1])   # a strided view


def test_throttle_is_due_once_per_period(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(ros.time, 'monotonic', lambda: now[0])
    throttle = ros.Throttle(1.0)
    due = []
    for _ in range(28):                   # 3.5 s in steps of 1/8 s (exact in binary)
        due.append(throttle.due())
        now[0] += 0.125
    # the first call at once, then one per second of the clock
    assert [i for i, d in enumerate(due) if d] == [0, 8, 16, 24]
    other = ros.Throttle(1.0)             # one per call site: independent
    assert other.due() and not other.due()
