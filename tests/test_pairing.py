"""The stamp pairer (sil_common.pairing) that the UIO bank node and the supervisor node
share: samples k and k-1 are never mixed, and every message it does not hand on is
counted as unpaired, out of order or invalid."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sil_common.pairing import StampPairer

SUPERVISOR_STREAMS = [f'/uio/residual_{i}' for i in range(1, 9)] + ['/y', '/u']


def test_pairing_never_mixes_samples():
    pairer = StampPairer({'y': 3, 'u': 3})
    y = {k: np.full(3, float(k)) for k in range(5)}
    u = {k: np.full(3, 10.0 * k) for k in range(5)}
    released = []
    # realtime order: y_{k+1} may come before u_k
    released += pairer.add('y', 0, y[0])
    released += pairer.add('y', 1, y[1])
    released += pairer.add('u', 0, u[0])
    released += pairer.add('u', 1, u[1])
    released += pairer.add('u', 2, u[2])      # y_2 lost
    released += pairer.add('y', 3, y[3])
    released += pairer.add('u', 3, u[3])      # completes 3: u_2 can never pair
    assert [s for s, _ in released] == [0, 1, 3]
    for stamp, parts in released:
        assert np.array_equal(parts['y'], y[stamp]) and np.array_equal(parts['u'], u[stamp])
    assert pairer.counters.unpaired == 1 and pairer.counters.released == 3
    assert pairer.add('y', 2, y[2]) == []            # late: out of order
    assert pairer.add('u', 4, [np.nan, 0, 0]) == []      # NaN
    assert pairer.add('u', 4, [0.0, 0.0]) == []          # wrong length
    assert pairer.counters.out_of_order == 1 and pairer.counters.invalid == 2
    assert 'NaN' not in pairer.last_problem and 'values' in pairer.last_problem
    assert pairer.counters.skipped == 4


@st.composite
def in_order_deliveries(draw):
    """Each stream delivers an increasing subset of stamps 0..n-1 (reliable QoS keeps a
    topic in order, losses allowed); the streams interleave arbitrarily."""
    n = draw(st.integers(1, 20))
    queues = {s: [k for k in range(n) if draw(st.booleans()) or draw(st.booleans())]
              for s in SUPERVISOR_STREAMS[:draw(st.integers(2, len(SUPERVISOR_STREAMS)))]}
    events = []
    while any(queues.values()):
        stream = draw(st.sampled_from(sorted(s for s, q in queues.items() if q)))
        events.append((stream, queues[stream].pop(0)))
    return events


@settings(max_examples=80, deadline=None)
@given(in_order_deliveries())
def test_in_order_streams_release_exactly_the_complete_stamps(events):
    streams = sorted({s for s, _ in events})
    pairer = StampPairer(streams)
    released = []
    for stream, stamp in events:
        released += pairer.add(stream, stamp * 1_000_000, (stream, stamp))
    delivered = {}
    for stream, stamp in events:
        delivered.setdefault(stamp, set()).add(stream)
    # independent characterisation: a stamp is released iff every stream delivered it
    complete = sorted(k for k, got in delivered.items() if got == set(streams))
    assert [t // 1_000_000 for t, _ in released] == complete
    for t, parts in released:            # each part is its own stream's message of t
        assert parts == {s: (s, t // 1_000_000) for s in streams}
    # messages of incomplete stamps older than the last complete one are counted lost
    last = complete[-1] if complete else -1
    lost = sum(len(got) for k, got in delivered.items() if k < last and k not in complete)
    assert pairer.counters.unpaired == lost
    assert pairer.counters.released == len(complete)
    assert pairer.counters.out_of_order == pairer.counters.invalid == 0
    waiting = {k for k in delivered if k > last}
    assert set(t // 1_000_000 for t in pairer.pending) == waiting


def test_unsized_streams_pass_values_on_for_the_consumer_to_judge():
    pairer = StampPairer(SUPERVISOR_STREAMS)
    released = []
    for stream in SUPERVISOR_STREAMS:
        bad = np.array([np.nan, 1.0]) if stream == '/uio/residual_3' else np.zeros(3)
        released += pairer.add(stream, 0, bad)
    ((stamp, parts),) = released
    assert stamp == 0 and np.isnan(parts['/uio/residual_3'][0])   # no judgement here
    assert parts['/uio/residual_3'].shape == (2,) and pairer.counters.invalid == 0


def test_duplicates_keep_the_first_and_late_stamps_are_refused():
    pairer = StampPairer(['a', 'b', 'c'])
    assert pairer.add('a', 5, 'first') == []
    assert pairer.add('a', 5, 'second') == []            # duplicate of a pending stamp
    assert pairer.add('b', 5, 'b5') == []
    assert pairer.pending_streams() == ['c']
    ((_, parts),) = pairer.add('c', 5, 'c5')
    assert parts == {'a': 'first', 'b': 'b5', 'c': 'c5'}
    assert pairer.add('b', 5, 'again') == [] and pairer.add('c', 4, 'old') == []
    assert pairer.counters.out_of_order == 3 and pairer.counters.released == 1
    assert 'at or before the last paired sample 5 ns' in pairer.last_problem
    assert pairer.pending_streams() == []


def test_incomplete_samples_are_bounded_and_the_oldest_counted_lost():
    pairer = StampPairer(['a', 'b'], max_pending=4)
    for k in range(10):
        assert pairer.add('a', k, k) == []
    assert sorted(pairer.pending) == [6, 7, 8, 9]
    assert pairer.counters.unpaired == 6 and 'more than 4 incomplete' in pairer.last_problem
    assert pairer.add('b', 8, 'b8') == [(8, {'a': 8, 'b': 'b8'})]
    assert pairer.counters.unpaired == 8 and sorted(pairer.pending) == [9]
