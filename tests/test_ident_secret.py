"""The 20 secret plants of the identification claim (slow: about 25 min on 2 cores)."""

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
    # Met for five parameters; the sway inertia m22 is reported, not asserted (see
    # docs/identify.md: its information is a sub-second lag of the sway velocity).
    for name in ("m11", "m33", "d11", "d22", "d33"):
        p = s["per_parameter"][name]
        assert p["median_abs_error"] <= 0.05 and p["within_10pct"] >= 19, (name, p)
    assert 0.6 <= s["coverage"] <= 1.0
    assert np.median([r["seconds"] for r in rows]) < 120
