"""The 20 secret plants of the identification claim (slow: 17 min on 2 loaded cores)."""

import numpy as np
import pytest

import bsrtrack as bt
from bsrtrack.ident.evaluate import evaluate, secret_plants, summarize
from bsrtrack.ident.excite import Plan, design_path, plan_scenario, write_csv


@pytest.mark.slow
def test_twenty_secret_plants(tmp_path):
    base = bt.load_scenario("tuned-adrc-plus")
    plan = Plan(duration=300.0)
    write_csv(tmp_path / "plan.csv", design_path(plan))
    sc = plan_scenario(base, tmp_path / "plan.csv", plan)
    rows = evaluate(sc, secret_plants(base.plant.as_array(), 20, 2026), tmp_path, base,
                    seed=2026)
    s = summarize(rows)
    print(s)
    # Each parameter within 5% at the median and within 10% for 19 of the 20; the 95%
    # intervals contain the truth for 80-100% of the 120 estimates.
    for name in ("m11", "m22", "m33", "d11", "d22", "d33"):
        p = s["per_parameter"][name]
        assert p["median_abs_error"] <= 0.05 and p["within_10pct"] >= 19, (name, p)
    assert 0.8 <= s["coverage"] <= 1.0
    assert np.median([r["cpu_seconds"] for r in rows]) < 60
