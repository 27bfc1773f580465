"""The feedback sample store: one writer thread, readers while it fills, a fixed size."""

from __future__ import annotations

import sys
import threading

import numpy as np
import pytest

from streamer.feedback.samples import MIN_CAPACITY, FeedbackSamples, capacity_for


def test_a_sample_covers_its_wheels_and_leaves_the_others_nan():
    store = FeedbackSamples(n_wheels=6, capacity=8)
    assert store.append(100, 0, (1.0, 2.0, 3.0, 4.0))      # a native CAN bank of wheels 0..3
    assert store.append(101, 4, (5.0, 6.0, 7.0, 8.0))      # bank 4..7 of a 6-wheel robot
    assert store.append(102, 2, (-9.0,))                   # one controller's sample
    t_ns, radps = store.rows()
    assert t_ns.tolist() == [100, 101, 102]
    np.testing.assert_array_equal(radps, [[1, 2, 3, 4, np.nan, np.nan],
                                          [np.nan] * 4 + [5, 6],
                                          [np.nan, np.nan, -9, np.nan, np.nan, np.nan]])
    assert [s.tolist() for s in store.wheel_series(2)] == [[100, 102], [3.0, -9.0]]


def test_a_full_store_counts_what_it_drops_and_a_wheel_out_of_range_is_refused():
    store = FeedbackSamples(n_wheels=2, capacity=3)
    assert not store.append(1, 2, (1.0,))
    assert store.out_of_range == 1 and store.count == 0
    for k in range(5):
        store.append(k, 0, (float(k), float(k)))
    assert (store.count, store.dropped) == (3, 2)
    assert store.rows()[0].tolist() == [0, 1, 2]
    assert store.rows(1, 2)[0].tolist() == [1]


def test_capacity_for_a_stream():
    assert capacity_for(0.0, 1000.0) == MIN_CAPACITY
    assert capacity_for(10.0, 400.0) == 6000  # 1.5 x 10 s x 400 samples/s
    with pytest.raises(ValueError):
        FeedbackSamples(0, 10)


def test_a_reader_never_sees_a_row_before_it_is_complete():
    n, total = 8, 60_000
    store = FeedbackSamples(n_wheels=n, capacity=total)
    bad: list[str] = []
    done = threading.Event()

    def write() -> None:
        for k in range(total):
            store.append(k, 0, [float(k)] * n)
        done.set()

    def read() -> None:
        while not done.is_set():
            t_ns, radps = store.rows()
            if t_ns.size and (np.isnan(radps).any() or not np.array_equal(radps[:, -1], t_ns)):
                bad.append(f"incomplete row among {t_ns.size}")
                return

    threads = [threading.Thread(target=write), threading.Thread(target=read)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as the interpreter can
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(interval)
    assert not bad
    assert store.count == total
