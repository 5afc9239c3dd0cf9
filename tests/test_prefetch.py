"""Reading ahead in a thread (vimocap.session.prefetch): the items and their order are the
iterator's, its exceptions reach the consumer at their item, and a consumer that stops early
stops the thread; the tracker's frames read ahead give the same RESULT as read in line."""

from __future__ import annotations

import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.session.prefetch import prefetched


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(), max_size=40), st.integers(0, 5))
def test_the_items_and_their_order_are_the_iterators(items, depth):
    assert list(prefetched(iter(items), depth)) == items


def test_an_exception_reaches_the_consumer_after_the_items_before_it():
    def items():
        yield 1
        yield 2
        raise OSError("frame 3: the mask file cannot be read")

    got = []
    with pytest.raises(OSError, match="frame 3"):
        for x in prefetched(items(), 2):
            got.append(x)
    assert got == [1, 2]


def test_a_consumer_that_stops_early_stops_the_thread():
    made = []

    def items():
        for i in range(1000):
            made.append(i)
            yield i

    it = prefetched(items(), 2)
    assert [next(it) for _ in range(3)] == [0, 1, 2]
    it.close()
    time.sleep(0.3)
    n = len(made)
    assert n <= 3 + 2 + 2  # what was consumed, the queue's depth and the item being made
    time.sleep(0.3)
    assert len(made) == n
    assert not any(t.name == "vimocap-prefetch" and t.is_alive() for t in threading.enumerate())


def test_the_items_are_made_in_another_thread_ahead_of_the_consumer():
    threads = []

    def items():
        for i in range(4):
            threads.append(threading.current_thread())
            yield i

    it = prefetched(items(), 3)
    assert next(it) == 0
    time.sleep(0.2)
    assert len(threads) == 4  # made ahead while the consumer waited
    assert all(t is not threading.main_thread() for t in threads)
    assert list(it) == [1, 2, 3]
    assert list(prefetched(items(), 0)) == [0, 1, 2, 3] and threads[-1] is threading.main_thread()


def test_depth_is_checked():
    with pytest.raises(ValueError, match="depth"):
        list(prefetched([1], -1))


def test_frames_read_ahead_give_the_same_result_as_read_in_line(tmp_path, monkeypatch):
    import numpy as np
    from _sessions import synced_synthetic_session

    import vimocap.stages.track as track_stage
    from vimocap.cli.main import main
    from vimocap.results.format import load_result
    from vimocap.synth import SynthConfig

    session = synced_synthetic_session(SynthConfig(duration=2.0, cameras=2, width=160, height=96, fps=25.0, seed=4),
                                       tmp_path / "session")
    args = ["--mode", "hybrid", "--particles", "30", "--layers", "2", "--refine-particles", "8", "--refine-layers",
            "1", "--width", "64", "--step", "3", "--init-refine", "1", "--passes", "2", "--no-progress"]
    assert track_stage.READ_AHEAD > 0
    assert main(["track", str(session), "--out", str(tmp_path / "ahead"), *args]) == 0
    monkeypatch.setattr(track_stage, "READ_AHEAD", 0)
    assert main(["track", str(session), "--out", str(tmp_path / "inline"), *args]) == 0
    a, b = load_result(tmp_path / "ahead"), load_result(tmp_path / "inline")
    assert a.poses.shape[0] > 5
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.arrays["energies"], b.arrays["energies"])
