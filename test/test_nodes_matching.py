"""StampMatcher without ROS: a node stand-in whose clock, publisher counts and timer the
test sets, so each waiting rule is shown in isolation (the nodes' tests show it in a graph)."""
from __future__ import annotations

import pytest

from aerial_manipulator.runtime.matching import MAX_PENDING, PUBLISHER_CACHE_S, Need, StampMatcher

MS = 1_000_000


class _Timer:
    def __init__(self) -> None:
        self.canceled = True
        self.timer_period_ns = 0
        self.resets = 0

    def is_canceled(self) -> bool:
        return self.canceled

    def reset(self) -> None:
        self.canceled = False
        self.resets += 1

    def cancel(self) -> None:
        self.canceled = True


class _Diag:
    def __init__(self) -> None:
        self.events: list[str] = []
        self.values: dict[str, str] = {}

    def event(self, name: str) -> None:
        self.events.append(name)


class _Node:
    """What StampMatcher uses of a GraphNode: steady clock, publisher counts, timer, diag."""

    def __init__(self) -> None:
        self.now = 0
        self.clock = 0
        self.sim_time = False
        self.publishers: dict[str, int] = {}
        self.queries: list[str] = []
        self.diag = _Diag()
        self.timer = _Timer()

    def steady_ns(self) -> int:
        return self.now

    def now_ns(self) -> int:          # the node clock the stamps are on (ROS time)
        return self.clock

    def clock_simulated(self) -> bool:
        return self.sim_time

    def count_publishers(self, topic: str) -> int:
        self.queries.append(topic)
        return self.publishers.get(topic, 0)

    def steady_timer(self, period_s, callback, *, autostart=True):
        self.poll = callback
        return self.timer

    def rejected(self, topic, reason, text) -> None:
        self.diag.event(f'rejected.{topic}.{reason}')


def _matcher(node, needs, **kw):
    out = []
    m = StampMatcher(node, needs, lambda s, v, matched, missing: out.append(
        (s, v, dict(matched), list(missing))), timeout_s=kw.pop('timeout_s', 1.0), **kw)
    return m, out


def test_same_waits_for_the_sample_stamped_t_and_before_for_the_latest_before_t():
    node = _Node()
    node.publishers = {'a': 1, 'b': 1}
    m, out = _matcher(node, {'a': Need.SAME, 'b': Need.BEFORE})
    m.add_primary(2 * MS, 'imu2')
    assert out == []                               # a(2) not in
    m.add_aux('a', 2 * MS, 'a2')
    assert [o[0] for o in out] == [2 * MS]         # b: no previous primary, nothing to wait for
    assert out[0][2]['a'] == (2 * MS, 'a2') and out[0][3] == ['b']
    m.add_aux('b', 1 * MS, 'b1')
    m.add_primary(4 * MS, 'imu4')
    m.add_aux('a', 4 * MS, 'a4')
    assert len(out) == 1                           # b must reach the previous stamp (2 ms)
    m.add_aux('b', 3 * MS, 'b3')
    assert out[1][2] == {'a': (4 * MS, 'a4'), 'b': (3 * MS, 'b3')} and out[1][3] == []


def test_up_to_waits_for_a_sample_at_or_after_t_and_takes_the_latest_at_or_before_t():
    """Need.UP_TO (feedforward_node's lockstep arm command): the command stamped t itself
    when it comes, and a sample stamped 1 ms before t is not enough to release t."""
    node = _Node()
    node.publishers = {'cmd': 1}
    m, out = _matcher(node, {'cmd': Need.UP_TO})
    m.add_aux('cmd', 1 * MS, 'c1')
    m.add_primary(2 * MS, 'imu2')
    assert out == []                               # c(2) may still come
    m.add_aux('cmd', 2 * MS, 'c2')
    assert out == [(2 * MS, 'imu2', {'cmd': (2 * MS, 'c2')}, [])]
    m.add_primary(4 * MS, 'imu4')
    m.add_aux('cmd', 5 * MS, 'c5')                 # past t: the latest at or before t is final
    assert out[1] == (4 * MS, 'imu4', {'cmd': (2 * MS, 'c2')}, [])


def test_a_topic_without_publishers_is_not_waited_for():
    node = _Node()
    m, out = _matcher(node, {'a': Need.SAME})
    m.add_primary(2 * MS, 'imu')
    assert out[0][3] == ['a'] and 'timeout.a' not in node.diag.events


def test_the_timeout_releases_a_sample_and_counts_it():
    node = _Node()
    node.publishers = {'a': 1}
    m, out = _matcher(node, {'a': Need.SAME}, timeout_s=0.02)
    m.add_primary(2 * MS, 'imu')
    assert out == [] and not node.timer.is_canceled()
    node.now += 20 * MS
    node.poll()
    assert out[0][3] == ['a'] and node.diag.events == ['timeout.a']
    assert not node.timer.is_canceled()     # a primary came in the period just ended
    node.poll()                              # a whole period with nothing: the timer stops
    assert node.timer.is_canceled()


def test_a_steady_stream_arms_the_timer_once():
    """rcl's timer reset ends the executor's next wait at once: armed per sample, the
    timer would cost a wake-up per tick. While samples flow it is armed once and kept."""
    node = _Node()
    node.publishers = {'a': 1}
    m, out = _matcher(node, {'a': Need.SAME}, timeout_s=0.02)
    for k in range(1, 51):
        m.add_primary(2 * k * MS, f'imu{k}')
        m.add_aux('a', 2 * k * MS, f'a{k}')
        node.now += 2 * MS
        if k % 5 == 0:
            node.poll()
    assert len(out) == 50 and node.timer.resets == 1 and not node.timer.is_canceled()
    node.poll()
    assert node.timer.is_canceled()
    m.add_primary(200 * MS, 'imu')           # the stream again: armed again
    assert node.timer.resets == 2 and not node.timer.is_canceled()


def test_a_topic_that_delivers_counts_as_published_before_the_graph_says_so():
    """The graph cache can report 0 publishers after the first samples arrived; the second
    sample must still wait for its auxiliary (a lockstep run repeats itself)."""
    node = _Node()
    m, out = _matcher(node, {'a': Need.SAME})
    m.add_primary(2 * MS, 'imu2')                  # no publisher known, nothing delivered
    assert out[0][3] == ['a']
    m.add_aux('a', 2 * MS, 'a2')
    node.now += 1 * MS
    m.add_primary(4 * MS, 'imu4')
    assert len(out) == 1                           # waits: a just delivered
    m.add_aux('a', 4 * MS, 'a4')
    assert out[1][2]['a'] == (4 * MS, 'a4')
    # a topic silent for longer than the window, with no publisher, is not waited for
    node.now += int(PUBLISHER_CACHE_S * 1e9) + 1
    m.add_primary(6 * MS, 'imu6')
    assert out[2][3] == ['a']


def test_a_zero_count_is_asked_again_and_a_positive_one_cached():
    """Under simulated time (lockstep: a 0 trusted early released ticks without inputs)."""
    node = _Node()
    node.sim_time = True
    m, out = _matcher(node, {'a': Need.SAME}, timeout_s=1.0)
    m.add_primary(2 * MS, 'imu2')
    m.add_primary(4 * MS, 'imu4')
    assert node.queries == ['a', 'a']              # 0 is not cached
    node.publishers['a'] = 1                       # the graph learns of the publisher
    m.add_primary(6 * MS, 'imu6')
    assert len(out) == 2 and node.queries == ['a'] * 3   # ... and the next sample waits
    node.publishers['a'] = 0                       # the publisher goes, nothing delivered:
    node.now += int(PUBLISHER_CACHE_S * 1e9) // 2
    node.poll()                                    # within the cache: still waiting,
    assert len(out) == 2 and node.queries == ['a'] * 3   # not asked again
    node.now += int(PUBLISHER_CACHE_S * 1e9)
    node.poll()                                    # past it: asked, 0, released
    assert node.queries == ['a'] * 4 and out[2][0] == 6 * MS and out[2][3] == ['a']


def test_a_substitute_with_publishers_stops_the_wait_for_its_topic():
    node = _Node()
    node.publishers = {'ff': 1, 'applied': 1}
    m, out = _matcher(node, {'ff': Need.BEFORE, 'applied': Need.SAME},
                      substitutes={'ff': 'applied'})
    m.add_primary(2 * MS, 'imu2')
    m.add_aux('applied', 2 * MS, 'x')
    m.add_primary(4 * MS, 'imu4')
    m.add_aux('applied', 4 * MS, 'y')
    assert [o[0] for o in out] == [2 * MS, 4 * MS]   # never waited for ff
    with pytest.raises(ValueError, match='substitute'):
        _matcher(node, {'ff': Need.BEFORE}, substitutes={'ff': 'applied'})


def test_a_refused_sample_releases_its_tick_at_once_without_a_timeout():
    """The aux sample stamped t came and was refused (wrong frame): t leaves at once with the
    topic missing (the node's fallback), and no timeout is counted for it."""
    node = _Node()
    node.publishers = {'a': 1}
    m, out = _matcher(node, {'a': Need.SAME}, timeout_s=0.02)
    m.add_primary(2 * MS, 'imu2')
    assert out == []
    m.refuse('a', 2 * MS)
    assert out[0][0] == 2 * MS and out[0][3] == ['a']
    m.refuse('imu', 4 * MS)                         # the primary's own: nothing pending, no-op
    m.add_primary(4 * MS, 'imu4')
    assert len(out) == 1                            # a(4) not refused: waited for
    m.add_aux('a', 4 * MS, 'a4')
    assert out[1][2]['a'] == (4 * MS, 'a4')
    assert not any(e.startswith('timeout') for e in node.diag.events)


def test_a_node_behind_answers_the_newest_complete_sample_and_counts_the_shed():
    """Three samples pending, then their auxiliaries in a burst: the matcher releases each as
    it completes unless its successor is complete too (then it is shed, counted)."""
    node = _Node()
    node.publishers = {'a': 1}
    m, out = _matcher(node, {'a': Need.SAME})
    for k in (2, 4, 6):
        m.add_primary(k * MS, f'imu{k}')
    m.buffers['a'].add(2 * MS, 'a2')                # arrived while the node was busy
    m.buffers['a'].add(4 * MS, 'a4')
    m.add_aux('a', 6 * MS, 'a6')
    assert [o[0] for o in out] == [6 * MS]
    assert node.diag.events.count('shed') == 2
    node = _Node()                                  # under sim time every sample is answered
    node.publishers, node.sim_time = {'a': 1}, True
    m, out = _matcher(node, {'a': Need.SAME})
    for k in (2, 4):
        m.add_primary(k * MS, f'imu{k}')
    m.buffers['a'].add(2 * MS, 'a2')
    m.add_aux('a', 4 * MS, 'a4')
    assert [o[0] for o in out] == [2 * MS, 4 * MS] and 'shed' not in node.diag.events
    # Need.BEFORE: the successor is complete once a sample at/after this one's stamp is in
    node = _Node()
    node.publishers = {'b': 1}
    m, out = _matcher(node, {'b': Need.BEFORE})
    m.add_primary(2 * MS, 'imu2')                   # nothing before: released
    m.add_primary(4 * MS, 'imu4')
    m.add_primary(6 * MS, 'imu6')
    assert [o[0] for o in out] == [2 * MS]
    m.add_aux('b', 5 * MS, 'b5')                    # ≥ 4 ms: 6 complete, so 4 is shed
    assert [o[0] for o in out] == [2 * MS, 6 * MS] and out[1][2]['b'] == (5 * MS, 'b5')
    assert node.diag.events.count('shed') == 1


def test_a_sample_older_than_the_augmentation_timeout_is_dropped_and_counted():
    node = _Node()
    node.publishers = {'a': 1}
    m, out = _matcher(node, {'a': Need.SAME})
    node.clock = 200 * MS
    m.add_primary(50 * MS, 'old')                   # 150 ms old when complete
    m.add_aux('a', 50 * MS, 'a')
    m.add_primary(150 * MS, 'fresh')                # 50 ms old: answered
    m.add_aux('a', 150 * MS, 'a')
    assert [o[0] for o in out] == [150 * MS] and node.diag.events == ['stale']
    assert node.diag.values['answered_age_max_ms'] == '50.000'
    node.clock = 20_000 * MS                        # 19.85 s behind: not on this clock
    m.add_primary(160 * MS, 'replayed')
    m.add_aux('a', 160 * MS, 'a')
    assert [o[0] for o in out] == [150 * MS, 160 * MS]
    node.sim_time, node.clock = True, 500 * MS        # sim time: the clock waits (lockstep)
    m.add_primary(170 * MS, 'old, simulated')
    m.add_aux('a', 170 * MS, 'a')
    assert [o[0] for o in out] == [150 * MS, 160 * MS, 170 * MS]


def test_overflow_drops_the_oldest_instead_of_answering_it_without_inputs():
    node = _Node()
    node.publishers = {'a': 1}
    m, out = _matcher(node, {'a': Need.SAME})
    for k in range(1, MAX_PENDING + 3):
        m.add_primary(k * MS, k)
    assert out == [] and node.diag.events.count('match_overflow') == 2
    m.add_aux('a', 3 * MS, 'a3')
    assert [o[0] for o in out] == [3 * MS]


def test_an_answer_of_the_graph_is_waited_for_only_under_simulated_time():
    """``control/feedforward`` for accel_estimator_node (the graph's answer to tick k−1):
    on a live clock tick k leaves when its other inputs are in, matched with the latest
    answer that has arrived before t and no timeout counted; under simulated time it waits
    for the answer to k−1 as any Need.BEFORE topic does (lockstep determinism)."""
    for sim_time in (False, True):
        node = _Node()
        node.sim_time = sim_time
        node.publishers = {'moment': 1, 'ff': 1}
        m, out = _matcher(node, {'moment': Need.SAME, 'ff': Need.BEFORE}, answers=('ff',))
        m.add_aux('ff', 1 * MS, 'ff1')
        m.add_primary(2 * MS, 'imu2')
        m.add_aux('moment', 2 * MS, 'm2')
        m.add_primary(4 * MS, 'imu4')
        m.add_aux('moment', 4 * MS, 'm4')          # ff's answer to 2 ms not in yet
        if sim_time:
            assert [o[0] for o in out] == [2 * MS]   # 4 ms waits for ff stamped >= 2 ms
            m.add_aux('ff', 3 * MS, 'ff3')
        assert [(o[0], o[2]['ff']) for o in out] == [
            (2 * MS, (1 * MS, 'ff1')), (4 * MS, (3 * MS, 'ff3') if sim_time else (1 * MS, 'ff1'))]
        assert not [e for e in node.diag.events if e.startswith('timeout')]
    with pytest.raises(ValueError, match='answers'):
        _matcher(_Node(), {'ff': Need.BEFORE}, answers=('other',))


def test_on_a_live_clock_a_zero_count_is_cached_but_a_delivering_topic_is_waited_for():
    """A topic without publishers is asked once per PUBLISHER_CACHE_S on a live clock, not
    once per sample; a sample it delivers makes the next primary wait for it at once."""
    node = _Node()
    m, out = _matcher(node, {'a': Need.SAME}, timeout_s=1.0)
    for k in range(1, 6):
        m.add_primary(2 * k * MS, f'imu{k}')
    assert node.queries == ['a'] and [o[3] for o in out] == [['a']] * 5
    m.add_aux('a', 10 * MS, 'a5')                 # its publisher not yet in the graph cache
    m.add_primary(12 * MS, 'imu6')
    assert len(out) == 5 and node.queries == ['a']          # waited for, not asked again
    m.add_aux('a', 12 * MS, 'a6')
    assert out[5][2]['a'] == (12 * MS, 'a6')
    node.now += int(PUBLISHER_CACHE_S * 1e9) + 1   # silent past the window: asked again
    m.add_primary(14 * MS, 'imu7')
    assert node.queries == ['a', 'a'] and out[6][3] == ['a']
