"""StampGuard (sil_common.stamps): the rules case by case, then against a second
implementation written over the whole history (hypothesis), and the two promises: a
regular timeline is adopted within ``reset_after`` samples whatever came before, and a
stray stamp more than ``max_jump`` away costs exactly its own sample."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sil_common.stamps import ACCEPT, AHEAD, BEHIND, RESET, StampGuard

TS = 1_000_000              # 1 kHz
JUMP = 1_000 * TS           # the default bound: 1 s
N = 10                      # the default reset_after


def verdicts(stamps, **options):
    guard = StampGuard(TS, **options)
    return [guard.admit(s) for s in stamps], guard


def timeline(start_ns, count):
    return [start_ns + k * TS for k in range(count)]


def test_defaults_are_one_second_and_ten_samples():
    guard = StampGuard(TS)
    assert (guard.max_jump_ns, guard.reset_after, guard.restart_window_ns) == (JUMP, N, N * TS)


def test_a_regular_stream_is_accepted_and_counted():
    result, guard = verdicts(timeline(5 * JUMP, 100))
    assert result == [ACCEPT] * 100
    assert (guard.counts.accepted, guard.counts.ahead, guard.counts.behind,
            guard.counts.resets) == (100, 0, 0, 0)


def test_a_gap_up_to_the_bound_is_accepted_beyond_it_refused():
    assert verdicts([5 * JUMP, 6 * JUMP])[0] == [ACCEPT, ACCEPT]           # exactly the bound
    result, guard = verdicts([5 * JUMP, 6 * JUMP + 1])
    assert result == [ACCEPT, AHEAD] and guard.counts.ahead == 1
    assert 'more than 1 s ahead of the last accepted 5000000000 ns' in guard.last_problem


def test_far_future_stamp_then_normal_samples_costs_one_sample():
    stamps = timeline(3 * JUMP, 50) + [2_000_000_000 * 10**9] + timeline(3 * JUMP + 50 * TS, 50)
    result, guard = verdicts(stamps)
    assert result == [ACCEPT] * 50 + [AHEAD] + [ACCEPT] * 50
    assert guard.last_ns == stamps[-1] and guard.counts.resets == 0


def test_warned_once_for_ahead_and_every_reset():
    guard = StampGuard(TS)
    warned = []
    for stamp in [5 * JUMP, 100 * JUMP, 5 * JUMP + TS, 200 * JUMP, 5 * JUMP + 2 * TS]:
        warned.append(guard.warrants_warning(guard.admit(stamp)))
    assert warned == [False, True, False, False, False]
    assert guard.counts.ahead == 2
    assert guard.warrants_warning(guard.admit(0))                       # restart: RESET
    assert not guard.warrants_warning(guard.admit(0))                   # duplicate: BEHIND


def test_duplicates_and_reordering_are_behind():
    result, guard = verdicts([5 * JUMP, 5 * JUMP, 5 * JUMP + 2 * TS, 5 * JUMP + TS])
    assert result == [ACCEPT, BEHIND, ACCEPT, BEHIND] and guard.counts.behind == 2
    assert 'not after the last accepted' in guard.last_problem


def test_far_future_first_sample_is_left_after_reset_after_samples():
    stamps = [2_000_000_000 * 10**9] + timeline(5 * JUMP, 20)
    result, guard = verdicts(stamps)
    assert result == [ACCEPT] + [BEHIND] * (N - 1) + [RESET] + [ACCEPT] * (20 - N)
    assert guard.counts.resets == 1 and guard.last_ns == stamps[-1]
    assert 'time reset: 10 stamps in a row' in guard.last_problem


def test_restart_near_zero_resets_at_once():
    result, guard = verdicts(timeline(20 * JUMP, 30) + timeline(0, 5))
    assert result == [ACCEPT] * 30 + [RESET] + [ACCEPT] * 4
    assert 'is a restart' in guard.last_problem
    # the window: a start up to reset_after samples in; later, and negative, stamps are not
    assert verdicts([20 * JUMP, (N - 1) * TS])[0] == [ACCEPT, RESET]
    assert verdicts([20 * JUMP, N * TS])[0] == [ACCEPT, BEHIND]
    assert verdicts([20 * JUMP, -TS])[0] == [ACCEPT, BEHIND]


def test_persistent_jump_forward_is_a_new_timeline():
    """A bag with a 10 s hole: refused for reset_after - 1 samples, then adopted."""
    stamps = timeline(JUMP, 30) + timeline(20 * JUMP, 30)
    result, _ = verdicts(stamps)
    assert result == [ACCEPT] * 30 + [AHEAD] * (N - 1) + [RESET] + [ACCEPT] * (30 - N)


def test_refused_stamps_that_do_not_follow_one_another_never_reset():
    """A stray publisher sending random far stamps between normal samples."""
    stray = [(100 + 7 * (k % 5)) * JUMP * (1 if k % 2 else -1) for k in range(40)]
    stamps = []
    for k, s in enumerate(stray):
        stamps += [5 * JUMP + k * TS, s]
    result, guard = verdicts(stamps)
    assert result[0::2] == [ACCEPT] * 40
    assert set(result[1::2]) == {AHEAD, BEHIND} and guard.counts.resets == 0


def test_a_run_of_refused_stamps_follows_on_within_the_bound_only():
    base = 100 * JUMP
    within = [base + k * JUMP for k in range(1, N + 1)]          # steps of exactly the bound
    beyond = [base + k * (JUMP + 1) for k in range(1, N + 1)]    # one ns more
    assert verdicts([0] + within)[0] == [ACCEPT] + [AHEAD] * (N - 1) + [RESET]
    assert verdicts([0] + beyond)[0] == [ACCEPT] + [AHEAD] * N
    backwards = [base - k * TS for k in range(N)]               # not after the previous one
    assert verdicts([2 * base] + backwards)[0] == [ACCEPT] + [BEHIND] * N
    assert verdicts([2 * base] + [base] * N)[0] == [ACCEPT] + [BEHIND] * N   # repeats


def test_an_accepted_sample_breaks_the_streak():
    old, new = timeline(5 * JUMP, 100), timeline(50 * JUMP, 100)
    stamps = [old[0]]
    for k in range(1, 40):            # N - 1 of the other timeline, then one of ours, ...
        stamps.append(new[k] if k % N else old[k])
    result, guard = verdicts(stamps)
    assert RESET not in result and guard.counts.resets == 0


def test_clear_forgets_the_timeline():
    guard = StampGuard(TS)
    guard.admit(50 * JUMP)
    guard.clear()
    assert guard.admit(5 * JUMP) == ACCEPT


@pytest.mark.parametrize('options', [dict(max_jump_ns=TS - 1), dict(reset_after=0)])
def test_nonsense_settings_are_refused(options):
    with pytest.raises(ValueError):
        StampGuard(TS, **options)


def reference_verdicts(stamps, jump=JUMP, n=N, window=N * TS):
    """The rules again, over the whole history: the run of refused stamps since the last
    accepted one is recomputed from the list instead of kept as a counter."""
    out, accepted, refused = [], [], []
    for s in stamps:
        if not accepted or accepted[-1] < s <= accepted[-1] + jump:
            out.append(ACCEPT)
        elif s < accepted[-1] and 0 <= s < window:
            out.append(RESET)
        else:
            refused.append(s)
            run = 1
            while run < len(refused) and \
                    refused[-run - 1] < refused[-run] <= refused[-run - 1] + jump:
                run += 1
            if run < n:
                out.append(AHEAD if s > accepted[-1] else BEHIND)
                continue
            out.append(RESET)
        accepted.append(s)
        refused = []
    return out


# stamps around a few timelines, so that jumps both within and beyond the bound occur
_stamp = st.one_of(st.integers(-3 * JUMP, 3 * JUMP), st.integers(0, 20 * TS),
                   st.sampled_from([0, JUMP, JUMP + 1, 2 * JUMP, 2**62]))


@settings(max_examples=300, deadline=None)
@given(st.lists(_stamp, max_size=60))
def test_same_verdicts_as_the_reference(stamps):
    assert verdicts(stamps)[0] == reference_verdicts(stamps)


@settings(max_examples=300, deadline=None)
@given(st.lists(_stamp, max_size=40), st.integers(-3 * JUMP, 2**62))
def test_any_history_then_a_regular_timeline_is_adopted_within_reset_after(prefix, start):
    result, _ = verdicts(prefix + timeline(start, 2 * N))
    tail = result[len(prefix):]
    assert set(tail[N - 1:N]) <= {ACCEPT, RESET} and tail[N:] == [ACCEPT] * N, tail


@settings(max_examples=300, deadline=None)
@given(st.integers(N, 500), st.integers(-2**62, 2**62))
def test_a_stray_stamp_beyond_the_bound_costs_its_own_sample(position, stray):
    normal = timeline(20 * JUMP, 1000)
    last = normal[position - 1]
    if last < stray <= last + JUMP or 0 <= stray < N * TS:
        stray = last + JUMP + 1          # inside the bound is a gap; near 0 a restart
    result, _ = verdicts(normal[:position] + [stray] + normal[position:])
    assert result.count(ACCEPT) == 1000 and result[position] in (AHEAD, BEHIND)


def test_stream_guards_reset_the_node_once_per_time_reset():
    from sil_common.stamps import StreamGuards
    guards = StreamGuards(['y', 'u'], TS)
    old, new = timeline(20 * JUMP, 50), timeline(500 * JUMP, 50)
    result = []
    for y, u in zip(old + new, old + new, strict=True):
        result += [guards.admit('y', y), guards.admit('u', u)]
    # y refused N - 1 times then resets; u, cleared by that reset, takes the new timeline
    # at its next stamp instead of refusing N - 1 more and resetting a second time
    assert result[:100] == [ACCEPT] * 100
    assert result[100:100 + 2 * N] == [AHEAD, AHEAD] * (N - 1) + [RESET, ACCEPT]
    assert result[100 + 2 * N:] == [ACCEPT] * (100 - 2 * N)
    assert guards.guards['y'].counts.resets == 1 and guards.guards['u'].counts.resets == 0
    assert guards.warrants_warning('y', RESET) and 'time reset' in guards.problem('y')
