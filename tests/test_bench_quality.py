"""bench/bench_quality.py's summary of a clean's re-syncs, printed under each case table."""

from bench_quality import resync_causes


def test_the_resync_summary_lists_frames_and_causes_in_the_order_met():
    # the kick's: two falls (the second seen earlier in the clip than the first, after its rewind)
    # and a drift still going at the clip's end
    line = resync_causes([71, 77, 350], [100, 92], [357], [])
    assert line == "at 71, 77, 350; falls seen 100, 92; end drift"
    assert resync_causes([17, 23], [], [23, 23], []) == "at 17, 23; end drift x2"
    assert resync_causes([5], [], [], [4]) == "at 5; failed steps 4"
    assert resync_causes([], [], [], []) == "none"
