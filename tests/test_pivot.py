"""The paper's pivot claim on the generated turn (bench/bench_pivot.py measures all four cases).

With Case 1 the planted foot follows the mocap's 82-degree turn without sliding where it touches the
floor or sinking; with Case 2 (classic cones at every point: no pivot) it keeps its heading through
the turn, because the planner plans a planted foot that keeps the heading it landed with when the
case lets no loaded foot turn (presets/cases, `[planted_foot] turns`), and Case 2's cones hold it
there; with Case 4 (no pivot cones, feet free to slide) the turn slides, on the floor. What does not
hold yet, and is not asserted: Case 1 turns the foot with its lowest point 5-10 mm up (above the
touch tolerance, where its cones are off, inside the band where it may still push) rather than on
the floor; and without the planner Case 2's QP follows the turn too, by lifting the loaded foot
(docs/findings.md, "The pivot claim")."""

from bench_pivot import measure


def test_case1_pivots_the_planted_foot_without_sliding():
    m = measure("case1", True)
    assert m["ref_yaw_deg"] > 75.0  # the clip turns the planted foot
    assert m["followed_pct"] >= 80.0
    assert m["toe_slip_mm"] < 5.0 and m["heel_slip_mm"] < 5.0  # no slide while touching
    assert m["deepest_mm"] < 0.5  # measured 0.00
    assert m["resyncs_in_turn"] == 0  # the clip leans into its stop: the body does not fall there


def test_case2_blocks_the_same_turn():
    m = measure("case2", True)
    assert m["ref_yaw_deg"] > 75.0
    assert abs(m["followed_pct"]) < 20.0  # measured -6 %: the foot keeps its heading
    assert m["lift_mm"] < 10.0 and m["deepest_mm"] < 0.5  # on the floor (measured 5.6 mm up at most)
    assert m["toe_slip_mm"] < 5.0 and m["heel_slip_mm"] < 5.0  # and not sliding round either
    assert m["resyncs_in_turn"] == 0


def test_case4_lets_the_same_turn_slide():
    m = measure("case4", True)
    assert m["followed_pct"] >= 80.0 and m["on_floor_pct"] >= 80.0
    assert m["heel_slip_mm"] > 50.0 and m["lift_mm"] < 5.0  # on the floor (touch tolerance), sliding
