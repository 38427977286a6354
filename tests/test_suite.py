"""check_controller on every controller, the compare command, animate."""

import csv

import pytest

from bsrtrack import ADRCConfig, ConfigError, PIDConfig, SMCConfig, check_controller
from bsrtrack.checks import ControllerCheckError
from bsrtrack.cli import main

CONTROLLERS = [ADRCConfig(yaw_reference="los"), PIDConfig(), SMCConfig()]
try:
    import casadi  # noqa: F401

    from bsrtrack.nmpc import NMPCConfig
    CONTROLLERS.append(NMPCConfig())
except ImportError:  # pragma: no cover - casadi is in the test extra
    pass


@pytest.mark.parametrize("config", CONTROLLERS, ids=lambda c: type(c).__name__)
def test_check_controller_on_every_controller(config):
    report = check_controller(config, duration=10.0)
    lo, hi = report["force_range"]
    assert 0.0 <= lo <= hi <= 2.0 and report["steps"] == 500


class _Broken:
    def reset(self, pose, reference):
        pass

    def step(self, t, pose, reference):
        return [1.0, 1.0, 3.0, 1.0]


class _Random:
    import random

    def reset(self, pose, reference):
        pass

    def step(self, t, pose, reference):
        return [1.0 + 0.1 * self.random.random()] * 4


def test_check_controller_catches_bound_violations_and_nondeterminism():
    with pytest.raises(ControllerCheckError, match="leave"):
        check_controller(_Broken(), duration=1.0)
    with pytest.raises(ControllerCheckError, match="deterministic"):
        check_controller(_Random(), duration=1.0)


def _small_config(tmp_path, with_nmpc=False):
    text = """
[compare]
base = "paper-straight-los"
seeds = 3
duration = 20.0
steady_window = 5.0
[controllers.adrc]
type = "adrc"
yaw_reference = "los"
[controllers.pid]
type = "pid"
""" + ("""[controllers.nmpc]
type = "nmpc"
resolve_every = 25
""" if with_nmpc else "") + """
[trajectories.line]
kind = "straight"
initial = [-1.8, -2.0, 0.7853981633974483]
[conditions.nominal]
set = []
[conditions.heavy]
set = ["plant.m11=6.0"]
"""
    path = tmp_path / "cmp.toml"
    path.write_text(text)
    return path


def test_compare_writes_csv_markdown_and_plots(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["compare", str(_small_config(tmp_path)), "--out", str(out)])
    assert code == 0
    rows = list(csv.DictReader((out / "compare.csv").open()))
    assert len(rows) == 2 * 1 * 2
    for col in ("controller", "scenario", "condition", "n_seeds", "ed_ss_mean", "ed_ss_std",
                "ed_rmse_mean", "iae_mean", "itae_mean", "etheta_max_mean", "settling_time_mean",
                "effort_mean", "smoothness_mean", "saturated_fraction_mean",
                "compute_us_per_step_mean"):
        assert col in rows[0], col
    assert all(r["n_seeds"] == "3" for r in rows)
    # The mismatch condition changes the plant, not the controllers' model.
    heavy = [r for r in rows if r["condition"] == "heavy" and r["controller"] == "adrc"][0]
    nominal = [r for r in rows if r["condition"] == "nominal" and r["controller"] == "adrc"][0]
    assert heavy["ed_rmse_mean"] != nominal["ed_rmse_mean"]
    assert "| adrc | line | nominal |" in (out / "compare.md").read_text()
    assert (out / "plots" / "line-heavy.png").stat().st_size > 1000
    assert main(["compare", str(_small_config(tmp_path)), "--out", str(out)]) == 2


def test_compare_with_nmpc(tmp_path):
    pytest.importorskip("casadi")
    out = tmp_path / "out"
    assert main(["compare", str(_small_config(tmp_path, True)), "--out", str(out),
                 "--seeds", "2"]) == 0
    rows = list(csv.DictReader((out / "compare.csv").open()))
    nmpc = [r for r in rows if r["controller"] == "nmpc"]
    assert len(nmpc) == 2 and float(nmpc[0]["compute_us_per_step_mean"]) > 0


def test_default_compare_config_is_valid():
    from bsrtrack.experiments.compare import load_compare_config
    cfg = load_compare_config()
    assert len(cfg.controllers) >= 4 and len(cfg.trajectories) >= 4 and len(cfg.conditions) >= 3
    assert cfg.seeds == 20 and "nmpc" in cfg.controllers and "adrc" in cfg.controllers


def test_compare_config_errors(tmp_path):
    from bsrtrack.experiments.compare import load_compare_config
    bad = tmp_path / "bad.toml"
    bad.write_text("[compare]\nseeds = 0\n[controllers.a]\ntype='adrc'\n"
                   "[trajectories.t]\nkind='circle'\n[conditions.c]\nset=[]\n")
    with pytest.raises(ConfigError, match="seeds"):
        load_compare_config(bad)
    bad.write_text("[controllers.a]\ntype='warp'\n[trajectories.t]\nkind='circle'\n"
                   "[conditions.c]\nset=[]\n")
    with pytest.raises(ConfigError, match="type must be one of"):
        load_compare_config(bad)


def test_animate_writes_a_gif(tmp_path):
    out = tmp_path / "a.gif"
    assert main(["animate", "paper-circle", "--out", str(out), "--set", "simulation.duration=6",
                 "--speed", "3", "--fps", "2"]) == 0
    from PIL import Image
    with Image.open(out) as im:
        assert im.n_frames == 4
    assert main(["animate", "paper-circle", "--out", str(out)]) == 2


def test_python_loop_handles_every_seed():
    # Stream keys of some seeds exceed 2**63; the Python-driven loop must take them.
    from bsrtrack import load_scenario, simulate
    from bsrtrack.kernels.loop import stream_keys

    class Hold:
        def reset(self, pose, reference):
            pass

        def step(self, t, pose, reference):
            return [1.0] * 4

    big = [s for s in range(40) if max(int(k) for k in stream_keys(s)) >= 2 ** 63]
    small = [s for s in range(40) if max(int(k) for k in stream_keys(s)) < 2 ** 63]
    sc = load_scenario("paper-circle", ["simulation.duration=1", "camera.noise=[0.01, 0.01, 0.01]"])
    for seed in (small[0], big[0]):
        assert simulate(sc, seed=seed, controller=Hold()).status == "lost"  # finished
