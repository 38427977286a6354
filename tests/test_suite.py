"""check_controller on every controller, the compare command, animate."""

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


def test_compare_reads_a_compare_file_of_earlier_versions(tmp_path):
    import pyarrow.parquet as pq
    out = tmp_path / "out"
    code = main(["compare", str(_small_config(tmp_path)), "--out", str(out)])
    assert code == 0
    runs = pq.read_table(out / "runs.parquet").to_pandas()
    assert len(runs) == 2 * 1 * 2 * 3  # controllers x trajectories x conditions x seeds
    for col in ("controller", "path", "set", "condition", "draw", "seed", "status",
                "failed_solves", "ed_ss", "ed_rmse", "iae", "itae", "etheta_max",
                "settling_time", "effort", "smoothness", "saturated_fraction"):
        assert col in runs.columns, col
    assert set(runs["set"]) == {"design"} and list(runs["seed"][:3]) == [0, 1, 2]
    # The mismatch condition changes the plant, not the controllers' model.
    adrc = runs[runs["controller"] == "adrc"]
    heavy = adrc[adrc["condition"] == "heavy"]["ed_rmse"].to_numpy()
    nominal = adrc[adrc["condition"] == "nominal"]["ed_rmse"].to_numpy()
    assert (heavy != nominal).all()
    assert "| line | nominal | adrc | 3 |" in (out / "COMPARISON.md").read_text()
    assert (out / "plots" / "line-heavy.png").stat().st_size > 1000
    assert main(["compare", str(_small_config(tmp_path)), "--out", str(out)]) == 2


def test_compare_with_nmpc(tmp_path):
    out = tmp_path / "out"
    assert main(["compare", str(_small_config(tmp_path, True)), "--out", str(out),
                 "--seeds", "2"]) == 0
    import bsrtrack
    res = bsrtrack.load_results(out)
    runs = res.to_pandas()
    nmpc = runs[runs["controller"] == "nmpc"]
    assert len(nmpc) == 2 * 2 and nmpc["failed_solves"].notna().all()
    assert runs[runs["controller"] != "nmpc"]["failed_solves"].isna().all()
    assert res.summary["controller_draws"] == {"adrc": 2, "pid": 2, "nmpc": 2}


def test_shipped_specs_are_valid():
    from bsrtrack.experiments.comparison import list_specs, load_spec
    assert list_specs() == ["grid", "protocol"]
    grid = load_spec("grid")
    assert len(grid.controllers) == 5 and len(grid.paths) == 4 and len(grid.conditions) == 3
    assert grid.draws == 20 and grid.decimate == 10 and grid.base == "paper-straight-los"
    assert all(not c.draw for c in grid.conditions.values())  # a grid: nothing drawn
    assert load_spec() == load_spec("protocol")


def test_compare_file_errors_name_the_key_as_written(tmp_path):
    from bsrtrack.experiments.comparison import load_spec
    bad = tmp_path / "bad.toml"
    bad.write_text("[compare]\nseeds = 0\n[controllers.a]\ntype='adrc'\n"
                   "[trajectories.t]\nkind='circle'\n[conditions.c]\nset=[]\n")
    with pytest.raises(ConfigError, match=r"^compare\.seeds must be an integer from 1"):
        load_spec(bad)
    bad.write_text("[controllers.a]\ntype='warp'\n[trajectories.t]\nkind='circle'\n"
                   "[conditions.c]\nset=[]\n[compare]\n")
    with pytest.raises(ConfigError, match="type must be one of"):
        load_spec(bad)
    bad.write_text("[compare]\n[controllers.a]\ntype='adrc'\n[trajectories.t]\nkind='circle'\n"
                   "radius = -1.0\n[conditions.c]\nset=[]\n")
    with pytest.raises(ConfigError, match=r"^trajectories\.t\.radius"):
        load_spec(bad)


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
