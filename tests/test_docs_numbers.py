"""The numbers the README and docs/paper-notes.md quote match a fresh run (seed 0).

Each claim: the file, the text it quotes (formatted from fresh values) and
the runs it comes from (scenario, overrides, metric).  Every run here is a
150 s single run of compiled code: the whole file takes a second or two.
"""

from pathlib import Path

import pytest

from bsrtrack import load_scenario, simulate

ROOT = Path(__file__).resolve().parents[1]
DEG = ["controller.yaw.units=deg"]
UNLIMITED = ["thrusters.f_min=-1e6", "thrusters.f_max=1e6"]


def _both(stem, overrides, metric):
    return [(stem.format(p=p), overrides, metric) for p in ("straight", "circle")]


CLAIMS = [
    # README, "Results against the paper"
    ("README.md", "| straight: e_d [m] | 0.087 | {:.4f} (+2.9%) | {:.4f} (no convergence) | "
     "{:.4f} |", [("paper-straight", [], "ed_ss"), ("paper-straight-as-printed", [], "ed_ss"),
                  ("paper-straight-los", [], "ed_ss")]),
    ("README.md", "| straight: surge speed [m/s] | 0.15 | {:.4f} | {:.4f} | {:.4f} |",
     [("paper-straight", [], "surge_ss"), ("paper-straight-as-printed", [], "surge_ss"),
      ("paper-straight-los", [], "surge_ss")]),
    ("README.md", "| straight: max e_theta [rad] | 0.0016 | {:.3f} | {:.2f} | {:.4f} |",
     [("paper-straight", [], "etheta_ss_max"), ("paper-straight-as-printed", [], "etheta_ss_max"),
      ("paper-straight-los", [], "etheta_ss_max")]),
    ("README.md", "| circle: e_d [m] | 0.059 | {:.4f} (+0.6%) | {:.4f} (no convergence) | "
     "{:.4f} |", [("paper-circle", [], "ed_ss"), ("paper-circle-as-printed", [], "ed_ss"),
                  ("paper-circle-los", [], "ed_ss")]),
    ("README.md", "| circle: surge speed [m/s] | 0.10 | {:.4f} | {:.4f} | {:.4f} |",
     [("paper-circle", [], "surge_ss"), ("paper-circle-as-printed", [], "surge_ss"),
      ("paper-circle-los", [], "surge_ss")]),
    ("README.md", "| circle: e_theta [rad] | 0.030 | {:.3f} | {:.2f} | {:.3f} |",
     [("paper-circle", [], "etheta_ss_mean"), ("paper-circle-as-printed", [], "etheta_ss_mean"),
      ("paper-circle-los", [], "etheta_ss_mean")]),
    # docs/paper-notes.md, the table of readings
    ("docs/paper-notes.md", "no convergence (e_d {:.2f} m straight, {:.2f} m circle)",
     _both("paper-{p}", ["controller.x.feedback=fal", "controller.y.feedback=fal",
                         "controller.yaw.feedback=fal"], "ed_ss")),
    ("docs/paper-notes.md", "`v_max = 0.14` on X/Y: e_d {:.4f} / {:.4f} m",
     _both("paper-{p}", ["controller.x.v_max=0.14", "controller.y.v_max=0.14"], "ed_ss")),
    ("docs/paper-notes.md", "Per-degree yaw with a x10: {:.2f} / {:.2f} m; x20: {:.2f} / {:.2f} m; "
     "x23: {:.4f} / {:.4f} m; x30: {:.4f} / {:.4f} m.",
     _both("paper-{p}-as-printed", DEG + ["thrusters.a=0.275"], "ed_ss")
     + _both("paper-{p}-as-printed", DEG + ["thrusters.a=0.55"], "ed_ss")
     + _both("paper-{p}", [], "ed_ss") + _both("paper-{p}", ["thrusters.a=0.825"], "ed_ss")),
    ("docs/paper-notes.md", "does not track (e_d {:.4f} / {:.4f} m, and the surge speed "
     "collapses to {:.3f} / {:.3f} m/s)",
     _both("paper-{p}-as-printed", UNLIMITED, "ed_ss")
     + _both("paper-{p}-as-printed", UNLIMITED, "surge_ss")),
    ("docs/paper-notes.md", "Euler on `paper-*`: {:.4f} / {:.4f} m; on `paper-*-los` {:.4f} / "
     "{:.4f} m", _both("paper-{p}", ["controller.eso=euler"], "ed_ss")
     + _both("paper-{p}-los", ["controller.eso=euler"], "ed_ss")),
    ("docs/paper-notes.md", "(e_d {:.1f} / {:.1f} m)",
     _both("paper-{p}", ["controller.eso_input=commanded"], "ed_ss")),
    ("docs/paper-notes.md", "`reference`: {:.4f} / {:.4f} m",
     _both("paper-{p}", ["controller.td_init=reference"], "ed_ss")),
    ("docs/paper-notes.md", "max e_theta {:.3f} rad (paper: 0.0016)",
     [("paper-straight", [], "etheta_ss_max")]),
]

_cache = {}


def _metric(name, overrides, metric):
    key = (name, tuple(overrides))
    if key not in _cache:
        _cache[key] = simulate(load_scenario(name, overrides), record_every=0).metrics
    return _cache[key][metric]


@pytest.mark.parametrize("doc,template,runs", CLAIMS,
                         ids=[f"{c[0]}:{c[1][:30]}" for c in CLAIMS])
def test_quoted_numbers_match_a_fresh_run(doc, template, runs):
    text = (ROOT / doc).read_text(encoding="utf-8")
    quoted = template.format(*(_metric(*r) for r in runs))
    assert quoted in text, f"{doc} should say: {quoted}"
