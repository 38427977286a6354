"""docs/analysis-notes.md: its code runs and its numbers are what it computes."""

import re
import warnings
from pathlib import Path

import pytest

ct = pytest.importorskip("control")
NOTE = Path(__file__).parent.parent / "docs" / "analysis-notes.md"


def test_the_notes_numbers_and_the_eigenvalue_check(capsys):
    text = NOTE.read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    scope = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exec(compile(code, str(NOTE), "exec"), scope)
    m = scope["channel_margins"](scope["ch"])
    rho = scope["rho"]
    from scipy.optimize import brentq
    lo = brentq(lambda k: rho(k) - 1, 0.05, 0.2, xtol=1e-14)
    hi = brentq(lambda k: rho(k) - 1, 3, 8, xtol=1e-14)
    # bsrtrack's margins are the eigenvalue edges of the stable range.
    assert m["gm_lower"] == pytest.approx(lo, rel=1e-9)
    assert m["gm_upper"] == pytest.approx(hi, rel=1e-9)
    assert f"{lo:.5f}" in text and f"{hi:.4f}" in text
    assert f"{m['gm_lower_db']:.2f}" in text and f"{m['pm']:.2f}" in text
    # python-control's gain margin is inside the stable range: no boundary.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm = ct.stability_margins(scope["ch"].loop)[0]
    if f"{gm:.3f}" != "0.358":
        pytest.skip(f"this python-control ({ct.__version__}) gives gm {gm:.4g}; "
                    "the note records 0.10.2's 0.358")
    assert lo < gm < hi and rho(gm) < 1
    assert f"rho(0.358)` = {rho(0.358):.6f}" in text
