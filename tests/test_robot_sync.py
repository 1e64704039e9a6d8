"""``ApproximateTimeSynchronizer`` pairs as ROS's message_filters.ApproximateTimeSynchronizer:
greedy at arrival, nearest queued partner within the slop, spread strictly below the slop,
each message used once, full queues drop their oldest stamp."""

from __future__ import annotations

import numpy as np
import pytest

from edgeseg.errors import InputError
from edgeseg.robot.sync import ApproximateTimeSynchronizer, pair_stamps

MS = 1_000_000


def test_pairs_within_slop_and_leaves_far_messages():
    sync = ApproximateTimeSynchronizer(2, slop_ns=30 * MS)
    assert sync.add(0, 0, "img0") is None
    assert sync.add(1, 10 * MS, "cloud0") == ("img0", "cloud0")
    assert sync.add(0, 100 * MS, "img1") is None
    assert sync.add(1, 140 * MS, "cloud1") is None  # 40 ms apart: over the slop
    counts = sync.counts()
    assert counts.matched == [1, 1] and counts.pending == [1, 1] and counts.unmatched == 2


def test_spread_must_be_strictly_below_the_slop():
    # ROS: candidates need |Δ| <= slop, the emitted set max - min < slop.
    assert pair_stamps([[0], [30 * MS]], slop_ns=30 * MS) == []
    assert pair_stamps([[0], [30 * MS - 1]], slop_ns=30 * MS) == [(0, 30 * MS - 1)]


def test_greedy_at_arrival_not_globally_optimal():
    # The image at 0 pairs with the cloud at 20 ms the moment it arrives, although a cloud at
    # 2 ms arrives next: message_filters never revisits an emitted set.
    sync = ApproximateTimeSynchronizer(2, slop_ns=30 * MS)
    sync.add(0, 0, "img@0")
    assert sync.add(1, 20 * MS, "cloud@20") == ("img@0", "cloud@20")
    assert sync.add(1, 2 * MS, "cloud@2") is None
    assert sync.counts().pending == [0, 1]


def test_nearest_queued_partner_wins_and_each_message_is_used_once():
    sync = ApproximateTimeSynchronizer(2, slop_ns=30 * MS)
    sync.add(0, 0, "a")
    sync.add(0, 15 * MS, "b")
    assert sync.add(1, 12 * MS, "x") == ("b", "x")  # 3 ms beats 12 ms
    assert sync.add(1, 13 * MS, "y") == ("a", "y")  # b is gone: a (13 ms) is next
    assert sync.add(1, 14 * MS, "z") is None        # nothing left to pair with


def test_full_queue_drops_its_oldest_and_counts_it():
    sync = ApproximateTimeSynchronizer(2, slop_ns=5 * MS, queue_size=3)
    for i in range(5):
        sync.add(0, i * 100 * MS, i)
    assert sorted(sync.queues[0]) == [200 * MS, 300 * MS, 400 * MS]
    assert sync.counts().evicted == [2, 0]
    # a second message with the same stamp replaces the first (a dict per topic in ROS)
    sync.add(0, 400 * MS, "again")
    assert sync.queues[0][400 * MS] == "again" and sync.counts().evicted == [3, 0]


def test_three_topics_need_every_pairwise_gap_below_the_slop():
    sync = ApproximateTimeSynchronizer(3, slop_ns=20 * MS)
    sync.add(0, 0, "a0")
    sync.add(1, 15 * MS, "b15")
    # c at 25 ms: within 20 ms of b but the set's spread (25 ms) is too wide
    assert sync.add(2, 25 * MS, "c25") is None
    assert sync.add(2, 10 * MS, "c10") == ("a0", "b15", "c10")


def _reference_pairs(image: list[int], depth: list[int], slop: int) -> list[tuple[int, int]]:
    """What message_filters emits for two topics, written out directly from its rule: on each
    arrival (in stamp order), take the other topic's queued stamp nearest to it within the
    slop (first queued wins a tie) if the gap is below the slop."""
    queues: list[list[int]] = [[], []]
    out = []
    for stamp, topic in sorted([(s, 0) for s in image] + [(s, 1) for s in depth]):
        other = queues[1 - topic]
        near = sorted((abs(s - stamp), i) for i, s in enumerate(other) if abs(s - stamp) <= slop)
        if near and near[0][0] < slop:
            partner = other.pop(near[0][1])
            out.append((stamp, partner) if topic == 0 else (partner, stamp))
        else:
            queues[topic].append(stamp)
            if len(queues[topic]) > 10:
                queues[topic].pop(0)
    return out


@pytest.mark.parametrize("seed", range(5))
def test_jittered_streams_with_missing_messages_pair_like_message_filters(seed):
    rng = np.random.default_rng(seed)
    period, slop = 100 * MS, 30 * MS
    n = 200
    base = np.arange(n) * period
    image = (base + rng.integers(-8 * MS, 8 * MS, n)).tolist()
    depth = (base + 4 * MS + rng.integers(-8 * MS, 8 * MS, n)).tolist()
    missing_image = set(rng.choice(n, 15, replace=False).tolist())
    missing_depth = set(rng.choice(n, 15, replace=False).tolist())
    image = [s for i, s in enumerate(image) if i not in missing_image]
    depth = [s for i, s in enumerate(depth) if i not in missing_depth]
    pairs = pair_stamps([image, depth], slop_ns=slop)
    assert pairs == _reference_pairs(image, depth, slop)
    # with jitter far below the period, every pair is a true pair and every frame that has
    # both halves is paired: the missing ones are left, never matched to a neighbour
    true_pairs = {i for i in range(n) if i not in missing_image and i not in missing_depth}
    assert len(pairs) == len(true_pairs)
    assert all(round(a / period) == round(b / period) for a, b in pairs)


def test_bad_arguments_are_input_errors():
    with pytest.raises(InputError, match="at least 2 topics"):
        ApproximateTimeSynchronizer(1, slop_ns=1)
    with pytest.raises(InputError, match="non-negative"):
        ApproximateTimeSynchronizer(2, slop_ns=-1)


def test_a_queue_of_one_keeps_only_the_newest_message():
    sync = ApproximateTimeSynchronizer(2, slop_ns=5 * MS, queue_size=1)
    assert sync.add(0, 0, "img0") is None
    assert sync.add(0, 50 * MS, "img1") is None  # img0 leaves the one-message queue
    assert sync.add(1, 52 * MS, "cloud1") == ("img1", "cloud1")
    with pytest.raises(InputError, match="queue size: expected at least 1, got 0"):
        ApproximateTimeSynchronizer(2, slop_ns=1, queue_size=0)


def test_default_queue_holds_ten_messages_per_topic():
    # 11 images, no cloud yet: the oldest is pushed out of the default queue of 10
    sync = ApproximateTimeSynchronizer(2, slop_ns=MS)
    for i in range(11):
        assert sync.add(0, i * MS, i) is None
    counts = sync.counts()
    assert counts.received == [11, 0] and counts.evicted == [1, 0] and counts.pending == [10, 0]
    assert counts.matched == [0, 0] and counts.unmatched == 11
    assert sorted(sync.queues[0]) == [i * MS for i in range(1, 11)]
    # pair_stamps' default too: the clouds at 20..30 ms take the images nearest first (10, 9, …);
    # the last cloud finds the queue empty, because the image at 0 was pushed out before
    images, clouds = [i * MS for i in range(11)], [(20 + i) * MS for i in range(11)]
    assert pair_stamps([images, clouds], slop_ns=100 * MS) == [((10 - k) * MS, (20 + k) * MS)
                                                                for k in range(10)]


def test_a_zero_slop_is_accepted_and_pairs_nothing():
    # the set's spread must be strictly below the slop: even equal stamps do not pair at 0
    sync = ApproximateTimeSynchronizer(2, slop_ns=0)
    assert sync.add(0, 5 * MS, "img") is None
    assert sync.add(1, 5 * MS, "cloud") is None
    assert sync.counts().pending == [1, 1] and sync.counts().received == [1, 1]


def test_slop_and_queue_size_are_keyword_only():
    # a bare number could be either (nanoseconds or messages): both must be named
    with pytest.raises(TypeError):
        ApproximateTimeSynchronizer(2, 30 * MS)
    with pytest.raises(TypeError):
        pair_stamps([[0], [1]], 30 * MS)


def test_a_late_message_pairs_with_those_queued_before_it():
    # an image stamped 0 (the bag's first instant) arriving after its cloud still pairs
    sync = ApproximateTimeSynchronizer(2, slop_ns=30 * MS)
    assert sync.add(1, 5 * MS, "cloud5") is None
    assert sync.add(0, 0, "img0") == ("img0", "cloud5")
    # three topics: c at 15 ms is within 20 ms of a (0) and of b (30) alone, but the set would
    # span 30 ms; a later a at 25 ms makes a set of spread 15 ms with the queued b and c
    sync = ApproximateTimeSynchronizer(3, slop_ns=20 * MS)
    assert sync.add(0, 0, "a0") is None and sync.add(1, 30 * MS, "b30") is None
    assert sync.add(2, 15 * MS, "c15") is None
    assert sync.add(0, 25 * MS, "a25") == ("a25", "b30", "c15")
    assert sync.counts().pending == [1, 0, 0]
