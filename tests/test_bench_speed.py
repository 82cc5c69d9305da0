"""bench_speed's repeated rows: each stage's fastest, and runs that clean differently are refused."""

from __future__ import annotations

import pytest
from bench_speed import STAGES, fastest, spread_text


def _run(seconds: dict[str, float], resyncs: int = 0, peak: float = 400.0, load: float = 0.5) -> dict:
    return {
        "clip": "walk",
        "loops": 1,
        "frames": 195,
        "fps": 30.0,
        "substeps": 4,
        "steps": 776,
        "resyncs": resyncs,
        "seconds": {k: seconds.get(k, 0.01) for k in STAGES},
        "simulate_cpu": seconds.get("simulate", 0.01),
        "peak_mb": peak,
        "load": (load, load, load),
    }


def test_the_fastest_of_each_stage_and_the_spread_of_the_cleans():
    slow_import = _run({"import": 0.20, "simulate": 0.40}, peak=410.0, load=0.9)
    slow_simulate = _run({"import": 0.10, "simulate": 0.60}, peak=430.0, load=0.3)
    row = fastest([slow_import, slow_simulate])
    assert row["seconds"]["import"] == 0.10
    assert row["seconds"]["simulate"] == 0.40
    assert row["simulate_cpu"] == 0.40
    assert row["peak_mb"] == 430.0 and row["load"][0] == 0.9
    # cleans (import..bake, six other stages at 0.01): 0.66 and 0.76
    assert row["spread"] == pytest.approx((0.76 - 0.66) / 0.66)
    assert spread_text([row]) == "; the repeated cleans of a row differed by 15-15 %"
    assert spread_text([fastest([slow_import])]) == ""


def test_runs_that_re_sync_differently_are_refused():
    with pytest.raises(SystemExit, match="re-syncs differ"):
        fastest([_run({}, resyncs=0), _run({}, resyncs=1)])
