"""The simulator's pacing without DDS: lockstep gate, stall clock, realtime deadlines, lag
gate (shared with replay) and the pacing parameters, on a clock the test drives.

Expected values come from the rule each class implements, computed here a second way
(which answers were in by when), never from the class itself.
"""

import heapq

import numpy as np
import pytest

from building_sim.pacing import LockstepGate, PacingSettings, RealtimeDeadlines
from sil_bag.replay_core import PaceGate as ReplayPaceGate
from sil_common.contract import COMMAND, DIAGNOSIS
from sil_common.pacing import PaceGate
from sil_common.parameters import ParameterError, load_parameters

TS_NS = 1_000_000
TS_S = 1e-3
RESIDUAL = '/uio/residual_8'


class DrivenClock:
    """Steady seconds that move only when the test (or a sleep) moves them; commands
    scheduled for a time are delivered when the clock passes it."""

    def __init__(self, start_s: float = 1000.0):
        self.t = start_s
        self.slept: list[float] = []
        self.events: list[tuple[float, int, int, np.ndarray]] = []
        self.deliver = None

    def now(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds
        while self.events and self.events[0][0] <= self.t:
            _, _, stamp, command = heapq.heappop(self.events)
            self.deliver(stamp, command)

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.advance(seconds)

    def schedule(self, at_s: float, stamp_ns: int, command: np.ndarray) -> None:
        heapq.heappush(self.events, (at_s, stamp_ns, stamp_ns, command))
        self.advance(0.0)                      # due now: delivered now


# -- lockstep ---------------------------------------------------------------------------
def test_lockstep_releases_each_sample_exactly_on_its_last_answer():
    """Answers to sample k (command and residual stamped t_k) come in random order among
    stale ones (stamped t_{k-1}) and ones after the release: the command of t_k comes out
    once, at the message that completes the pair, and only the stale ones seen while the
    gate waited are counted as ignored."""
    rng = np.random.default_rng(5)
    gate = LockstepGate(TS_NS, [COMMAND, RESIDUAL], {}, timeout_s=10.0)
    expected_ignored = 0
    for k in range(300):
        gate.wait_for(k)
        answer = np.full(3, float(k))
        messages = [('command', k, answer), ('residual', k, None)]
        if k > 0:
            messages += [('command', k - 1, np.zeros(3)), ('residual', k - 1, None)]
        order = rng.permutation(len(messages))
        completing = max(int(np.flatnonzero(order == i)[0]) for i in (0, 1))
        expected_ignored += sum(1 for position, i in enumerate(order)
                                if i >= 2 and position < completing)
        released = []
        for position, i in enumerate(order):
            kind, index, command = messages[i]
            result = (gate.command(index * TS_NS, command) if kind == 'command'
                      else gate.stamp(RESIDUAL, index * TS_NS))
            if result is not None:
                released.append((position, result))
        assert len(released) == 1 and released[0][0] == completing
        assert released[0][1] is answer
        assert not gate.waiting                    # closed until the next sample is out
    assert gate.ignored == expected_ignored > 0


def test_lockstep_drops_everything_uncounted_while_closed():
    gate = LockstepGate(TS_NS, [COMMAND], {}, timeout_s=1.0)
    assert gate.command(0, np.ones(3)) is None            # before the start
    gate.wait_for(0)
    assert gate.command(0, np.ones(3)) is not None
    assert gate.command(0, np.ones(3)) is None            # a duplicate after the release
    gate.wait_for(1)
    gate.close()                                          # the run ended (stall, last sample)
    assert gate.command(TS_NS, np.ones(3)) is None
    assert gate.ignored == 0 and gate.missing() == [] and not gate.stalled()


def test_the_command_is_awaited_even_when_not_a_lockstep_topic():
    gate = LockstepGate(TS_NS, [RESIDUAL], {}, timeout_s=1.0)
    gate.wait_for(0)
    assert gate.stamp(RESIDUAL, 0) is None
    assert gate.missing() == [COMMAND]
    command = np.array([1.0, 2.0, 3.0])
    assert gate.command(0, command) is command


def test_lag_stream_holds_sample_k_plus_1_until_its_stamp_is_within_the_lag_of_t_k():
    """lockstep_max_lag /fdi/diagnosis=50, a diagnosis every 40 samples delivered only when
    the test chooses: sample k+1 is computed iff k <= 50 + the latest diagnosis index."""
    lag = 50
    gate = LockstepGate(TS_NS, [COMMAND], {DIAGNOSIS: lag}, timeout_s=1.0)
    latest_diagnosis = None
    k = 0
    computed = []
    gate.wait_for(0)
    for _ in range(400):
        released = gate.command(k * TS_NS, np.zeros(3))
        allowed = k < lag or (latest_diagnosis is not None and k - latest_diagnosis <= lag)
        assert (released is not None) == allowed, k
        if released is None:
            # the monitor catches up by one diagnosis (stamped every 40 samples, <= k)
            latest_diagnosis = 0 if latest_diagnosis is None else latest_diagnosis + 40
            released = gate.lag(DIAGNOSIS, latest_diagnosis * TS_NS)
            assert (released is not None) == (k - latest_diagnosis <= lag), k
            if released is None:
                continue
        computed.append(k)
        k += 1
        gate.wait_for(k)
    assert computed == list(range(len(computed))) and len(computed) > 300


def test_the_last_sample_waits_for_the_final_lag_streams():
    """/uio/residuals may lag 500 samples while the run goes on, but the last sample's
    command is released only once the residuals stamped with it are in (nothing of the
    bank still in flight when the run ends), and it says so while it waits."""
    gate = LockstepGate(TS_NS, [COMMAND], {RESIDUAL: 500}, timeout_s=1.0,
                        final_topics=[RESIDUAL])
    gate.wait_for(10)                                   # not the last: the lag is enough
    assert gate.command(10 * TS_NS, np.zeros(3)) is not None
    gate.wait_for(11, final=True)
    assert gate.command(11 * TS_NS, np.zeros(3)) is None
    assert gate.missing() == [f'{RESIDUAL} (the last sample, 0.011 s)']
    assert gate.lag(RESIDUAL, 10 * TS_NS) is None       # one behind: still waiting
    released = gate.lag(RESIDUAL, 11 * TS_NS)
    assert released is not None and gate.missing() == []
    # a stream published every 100 samples: within 99 of the last sample is enough
    gate = LockstepGate(TS_NS, [COMMAND], {DIAGNOSIS: 500}, timeout_s=1.0,
                        final_topics={DIAGNOSIS: 99})
    gate.wait_for(250, final=True)
    gate.lag(DIAGNOSIS, 150 * TS_NS)
    assert gate.command(250 * TS_NS, np.zeros(3)) is None       # 100 behind: waits
    assert gate.lag(DIAGNOSIS, 151 * TS_NS) is not None         # 99 behind: done
    settings = PacingSettings.from_parameters(load_parameters(overrides={
        'simulator.lockstep_max_lag': [f'{DIAGNOSIS}=500', f'{RESIDUAL}=500'],
        'simulator.lockstep_final_topics': [RESIDUAL, f'{DIAGNOSIS}=99']}))
    assert dict(settings.lockstep_final_topics) == {RESIDUAL: 0, DIAGNOSIS: 99}


def test_lag_stamps_count_while_closed_and_out_of_order():
    gate = LockstepGate(TS_NS, [COMMAND], {DIAGNOSIS: 0}, timeout_s=1.0)
    assert gate.lag(DIAGNOSIS, 7 * TS_NS) is None          # before sample 7 is even out
    assert gate.lag(DIAGNOSIS, 3 * TS_NS) is None          # older: the latest stays 7
    gate.wait_for(7)
    assert gate.command(7 * TS_NS, np.zeros(3)) is not None
    gate.wait_for(8)
    assert gate.command(8 * TS_NS, np.zeros(3)) is None
    assert gate.missing() == [f'{DIAGNOSIS} (latest 0.007 s, needs 0.008 s)']


def test_stall_clock_counts_from_the_start_of_each_wait():
    """Stalled means: waiting for sample k's answers longer than the timeout, on the steady
    clock, from wait_for(k); a message that does not complete the answers does not reset it."""
    clock = DrivenClock()
    gate = LockstepGate(TS_NS, [COMMAND, RESIDUAL], {}, timeout_s=0.3, now=clock.now)
    clock.advance(5.0)                         # time before the start never counts
    gate.wait_for(0)
    clock.advance(0.2)
    assert gate.stamp(RESIDUAL, 0) is None     # half the answer: no progress
    assert not gate.stalled() and gate.missing() == [COMMAND]
    clock.advance(0.09)
    assert not gate.stalled()                  # 0.29 s
    clock.advance(0.02)
    assert gate.stalled()                      # 0.31 s
    assert gate.command(0, np.zeros(3)) is not None
    clock.advance(10.0)                        # between samples (plant step): closed
    assert not gate.stalled()
    gate.wait_for(1)
    clock.advance(0.29)
    assert not gate.stalled() and gate.missing() == [COMMAND, RESIDUAL]
    clock.advance(0.02)
    assert gate.stalled()


# -- realtime ---------------------------------------------------------------------------
def run_deadlines(n_steps, answer_delay_s, step_cost_s=None, m=3):
    """Drive RealtimeDeadlines like the node does: publish sample 0, then at each deadline
    step with the command it gives and publish the next sample; the controller answers
    sample j ``answer_delay_s[j]`` after it is published with the command c_j = j + 1."""
    clock = DrivenClock()
    deadlines = RealtimeDeadlines(TS_S, m, now=clock.now, sleep=clock.sleep)
    clock.deliver = deadlines.hold
    origin = clock.now()
    answers = [np.full(m, j + 1.0) for j in range(n_steps)]

    def publish(j):
        clock.schedule(clock.now() + answer_delay_s[j], j * TS_NS, answers[j])

    used = []
    commands = deadlines.commands(n_steps)
    publish(0)
    for k, command in enumerate(commands, start=1):
        used.append(command)
        if step_cost_s is not None:
            clock.advance(step_cost_s[k])
        if k < n_steps:
            publish(k)
    return deadlines, used, origin, clock


def test_realtime_late_commands_counted_exactly_and_the_latest_held():
    """Answers take 0.3 Ts, except for a chosen set: 1.5 Ts (in after the next deadline)
    and 2.5 Ts (overtaken by the answer to the next sample, so never used). Deadline k uses
    the newest answer j with j Ts + delay_j <= k Ts; late iff that is not j = k - 1."""
    n = 400
    rng = np.random.default_rng(2)
    delay_periods = np.full(n, 0.3)
    delay_periods[0] = 1.5                                   # the very first answer late
    delay_periods[rng.choice(np.arange(1, n), 40, replace=False)] = 1.5
    delay_periods[rng.choice(np.flatnonzero(delay_periods == 0.3), 20, replace=False)] = 2.5
    deadlines, used, _, clock = run_deadlines(n, delay_periods * TS_S)

    expected_late = 0
    for k in range(1, n + 1):
        arrived = [j for j in range(k) if j + delay_periods[j] <= k]
        held = max(arrived) if arrived else None
        expected_late += held != k - 1
        expected = np.zeros(3) if held is None else np.full(3, held + 1.0)
        np.testing.assert_array_equal(used[k - 1], expected, err_msg=f'deadline {k}')
    assert deadlines.late_commands == expected_late
    assert expected_late == 1 + 40 + 20     # one per late answer: the rule is not vacuous
    assert deadlines.overruns == 0 and len(clock.slept) == n


def test_realtime_sleeps_to_each_deadline_and_counts_overruns():
    """A plant step of 3.5 Ts at deadline j puts the loop 2.5, 1.5 and 0.5 periods behind
    deadlines j+1..j+3: two overruns (> 1 period behind), no sleep at those three, back on
    the grid at j+4; no sample is skipped. Answers are immediate: never late."""
    n = 100
    slow = {10: 3.5, 50: 3.5, 80: 1.8}                     # 1.8 Ts: 0.8 behind, no overrun
    cost = {k: slow.get(k, 0.0) * TS_S for k in range(1, n + 1)}
    deadlines, used, origin, clock = run_deadlines(n, np.zeros(n), cost)
    assert len(used) == n
    assert deadlines.overruns == 4 and deadlines.late_commands == 0
    behind = {j + i for j, c in slow.items() for i in range(1, int(np.ceil(c)))}
    assert len(clock.slept) == n - len(behind)
    # the loop ends at deadline n plus the last step: the deadlines did not drift
    assert clock.now() == pytest.approx(origin + n * TS_S, abs=1e-9)


def test_realtime_polls_at_each_deadline_before_it_reads_the_command():
    """RealtimeDeadlines(poll=...): the plant's own take of the commands that have
    arrived, once per deadline, after the sleep and before the held command is read - so
    an answer the poll takes at deadline k counts for deadline k. Here the answers reach
    the reader (a list) 0.3 Ts after their sample and only the poll moves them to the hold:
    none is late, and each deadline's command is the answer to the sample before."""
    n = 200
    clock = DrivenClock()
    arrived: list[tuple[int, np.ndarray]] = []
    clock.deliver = lambda stamp, command: arrived.append((stamp, command))
    polls: list[float] = []

    def poll():
        polls.append(clock.now())
        while arrived:
            deadlines.hold(*arrived.pop(0))

    deadlines = RealtimeDeadlines(TS_S, 3, now=clock.now, sleep=clock.sleep, poll=poll)
    origin = clock.now()
    used = []
    clock.schedule(origin + 0.3 * TS_S, 0, np.full(3, 1.0))
    for k, command in enumerate(deadlines.commands(n), start=1):
        used.append(command)
        if k < n:
            clock.schedule(clock.now() + 0.3 * TS_S, k * TS_NS, np.full(3, k + 1.0))
    assert polls == pytest.approx([origin + k * TS_S for k in range(1, n + 1)], abs=1e-9)
    for k in range(1, n + 1):
        np.testing.assert_array_equal(used[k - 1], np.full(3, float(k)), err_msg=f'{k}')
    assert deadlines.late_commands == 0
    # without the poll the same answers never reach the hold: every deadline late
    clock2 = DrivenClock()
    clock2.deliver = lambda stamp, command: None
    unpolled = RealtimeDeadlines(TS_S, 3, now=clock2.now, sleep=clock2.sleep)
    assert len(list(unpolled.commands(n))) == n and unpolled.late_commands == n


def test_realtime_keeps_only_the_newest_command():
    deadlines = RealtimeDeadlines(TS_S, 2, now=lambda: 0.0, sleep=lambda s: None)
    deadlines.hold(5 * TS_NS, np.array([5.0, 5.0]))
    deadlines.hold(4 * TS_NS, np.array([4.0, 4.0]))     # overtaken: dropped
    assert deadlines.command_ns == 5 * TS_NS and deadlines.command[0] == 5.0


# -- the lag gate replay and the simulator share ------------------------------------------
def test_replay_and_simulator_use_one_pace_gate():
    assert ReplayPaceGate is PaceGate


def test_pace_gate_lets_the_first_lag_samples_go_then_follows_the_answers():
    """Replay from a bag starting at 5 s, lag 20: sample t goes out iff t - 5 s < 20 Ts or
    the latest answer is >= t - 20 Ts."""
    first = 5_000_000_000
    gate = PaceGate(20, TS_NS)
    answers = {first + 3 * TS_NS, first + 40 * TS_NS, first + 10 * TS_NS}
    for stamp in sorted(answers, reverse=True):            # out of order: the latest stays
        gate.answered(stamp)
    for k in range(100):
        t = first + k * TS_NS
        assert gate.may_publish(t, first) == (k < 20 or k - 40 <= 20), k


# -- parameters -------------------------------------------------------------------------
def test_pacing_settings_from_the_parameter_file():
    settings = PacingSettings.from_parameters(load_parameters(overrides={
        'simulator.lockstep_topics': RESIDUAL,               # one string: a list of one
        'simulator.lockstep_max_lag': [f'{DIAGNOSIS}=500', ''],
        'simulator.required_subscribers': ['/building/measurement=4', COMMAND]}))
    assert settings.mode == 'lockstep' and settings.lockstep_topics == (RESIDUAL,)
    assert dict(settings.lockstep_max_lag) == {DIAGNOSIS: 500}
    assert dict(settings.required_subscribers) == {'/building/measurement': 4, COMMAND: 1}
    assert settings.lockstep_timeout_s == 10.0


@pytest.mark.parametrize(('overrides', 'message'), [
    ({'simulator.lockstep_timeout_s': 0.0}, 'lockstep_timeout_s must be positive, got 0'),
    ({'simulator.lockstep_max_lag': ['/fdi/diagnosis=many']},
     "simulator.lockstep_max_lag: '/fdi/diagnosis=many' is not topic=count"),
    ({'simulator.mode': 'fast'}, 'simulator.mode'),
    ({'simulator.lockstep_final_topics': [RESIDUAL]},
     f'simulator.lockstep_final_topics: {RESIDUAL} is not a simulator.lockstep_max_lag'),
])
def test_bad_pacing_parameters_give_one_line_errors(overrides, message):
    with pytest.raises(ParameterError) as error:
        PacingSettings.from_parameters(load_parameters(overrides=overrides))
    assert message in str(error.value) and '\n' not in str(error.value)


def test_realtime_lateness_histogram_and_percentiles_match_the_wake_ups():
    """Each sleep oversleeps by a random amount (a few by more than a period, so the
    deadlines after them are reached late without a sleep): the lateness histogram equals
    the one of the times the deadlines were really reached (read off the clock at each
    yield), its percentiles are the upper edges of the bins of the order statistics, and an
    overrun is a deadline reached more than a period late, slept to or not."""
    from building_sim.pacing import LATENESS_BIN_S, LATENESS_BINS
    n = 3000
    rng = np.random.default_rng(7)
    oversleep = list(rng.exponential(0.15e-3, n))
    for i in rng.choice(n, 12, replace=False):
        oversleep[i] = 2.6e-3
    clock = DrivenClock()
    clock.deliver = lambda stamp, command: None

    def sleep(seconds):
        clock.sleep(seconds + oversleep.pop(0))

    deadlines = RealtimeDeadlines(TS_S, 3, now=clock.now, sleep=sleep)
    origin = clock.now()
    reached = [clock.now() for _ in deadlines.commands(n)]
    lateness = np.array(reached) - (origin + np.arange(1, n + 1) * TS_S)
    bins = np.clip(np.floor(np.maximum(lateness, 0.0) / LATENESS_BIN_S), 0, LATENESS_BINS - 1)
    expected = np.bincount(bins.astype(int), minlength=LATENESS_BINS)
    assert deadlines.lateness_counts == expected.tolist()
    assert (lateness > 2 * TS_S).sum() >= 12 and deadlines.overruns == (lateness > TS_S).sum()
    ordered = np.sort(lateness)
    for q in (50, 90, 99, 100):
        value = ordered[int(np.ceil(q / 100 * n)) - 1]
        edge = (np.floor(value / LATENESS_BIN_S) + 1) * LATENESS_BIN_S
        assert deadlines.lateness_percentile_s(q) == pytest.approx(edge, rel=1e-12), q
    assert RealtimeDeadlines(TS_S, 3).lateness_percentile_s(99) is None
