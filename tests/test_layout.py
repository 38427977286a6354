"""Field tables of the kernel vectors: lookup and packing by name, order checks."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bsrtrack.kernels.outputs as outputs_module
from bsrtrack import load_scenario, simulate
from bsrtrack.kernels import loop as L
from bsrtrack.kernels.layout import Layout, LayoutError
from bsrtrack.kernels.outputs import OUTPUTS
from bsrtrack.kernels.tracking import AC_WO, ADRC_PARAMS, CH_YAW


def test_offsets_follow_the_table_by_name():
    ch = Layout("channel", "kp kd wo")
    cp = Layout("params", ["type", ("x", ch), ("yaw", ch), ("ring", 3), "h"])
    assert cp.names == ("type", "x_kp", "x_kd", "x_wo", "yaw_kp", "yaw_kd", "yaw_wo",
                        "ring[0]", "ring[1]", "ring[2]", "h")
    assert cp.at("yaw yaw_wo ring h") == (4, 6, 7, 10)
    assert cp["yaw"] + ch["wo"] == cp["yaw_wo"]
    # Reordering the table moves the offsets with it.
    swapped = Layout("channel", "wo kp kd")
    assert swapped["wo"] == 0 and swapped["kd"] == 2


def test_pack_needs_every_field_and_refuses_unknown_ones():
    lay = Layout("thing", ["a", "b", ("c", 2)])
    np.testing.assert_array_equal(lay.pack({"b": 2.0, "a": 1.0, "c": [3.0, 4.0]}),
                                  [1.0, 2.0, 3.0, 4.0])
    with pytest.raises(LayoutError, match=r"^thing: no value for c\[0\], c\[1\]$"):
        lay.pack({"a": 1.0, "b": 2.0})
    with pytest.raises(LayoutError, match="^thing has no field 'd'; fields: a, b, c$"):
        lay.pack({"a": 1.0, "b": 2.0, "c": [0, 0], "d": 5.0})
    with pytest.raises(LayoutError, match="field 'a' appears twice"):
        Layout("dup", "a b a")


def test_yaw_wo_from_the_scenario_to_the_kernel_slot_by_name():
    # The TOML key controller.yaw.wo -> ChannelGains.wo -> ADRC_PARAMS "yaw_wo"
    # -> tracking.CH_YAW + AC_WO, the slot eso_gains reads.
    sc = load_scenario("paper-circle", ["controller.yaw.wo=13.5"])
    cp = sc.controller.as_array(sc.simulation.period)
    assert cp[ADRC_PARAMS["yaw_wo"]] == 13.5
    assert CH_YAW + AC_WO == ADRC_PARAMS["yaw_wo"]


def _exec_outputs(source):
    """Execute the outputs module's source as a module of its own."""
    ns = {"__name__": "bsrtrack.kernels._outputs_copy", "__package__": "bsrtrack.kernels"}
    exec(compile(source, "outputs_copy.py", "exec"), ns)
    return ns


def test_a_misordered_output_table_is_caught_at_import():
    source = Path(outputs_module.__file__).read_text()
    assert _exec_outputs(source)["O_F1"] == 0  # the real table passes
    # Swap two propeller forces: the allocator writes out[0:4] as f1..f4.
    bad = source.replace('"f1", "f2", "f3", "f4"', '"f2", "f1", "f3", "f4"')
    assert bad != source
    with pytest.raises(LayoutError, match="^controller outputs: kernels read f1 f2 f3 f4 as "
                                          "consecutive fields, but 'f2' is at 0, not 2$"):
        _exec_outputs(bad)
    # Move the forces off the front.
    bad = source.replace('"f1", "f2", "f3", "f4", "tau_u_dem"',
                         '"tau_u_dem", "f1", "f2", "f3", "f4"')
    with pytest.raises(LayoutError, match=r"^controller outputs: block f1\.\. must start at 0, "
                                          "starts at 1$"):
        _exec_outputs(bad)


def test_the_check_survives_python_O(tmp_path):
    source = Path(outputs_module.__file__).read_text()
    bad = source.replace('"f1", "f2", "f3", "f4"', '"f1", "f3", "f2", "f4"')
    script = tmp_path / "misordered.py"
    script.write_text("import sys\nns = {'__name__': 'x', '__package__': 'bsrtrack.kernels'}\n"
                      f"exec(compile({bad!r}, 'copy.py', 'exec'), ns)\n")
    run = subprocess.run([sys.executable, "-O", str(script)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode != 0
    assert "LayoutError: controller outputs: kernels read f1 f2 f3 f4" in run.stderr


def test_trace_blocks_are_where_the_recorder_writes():
    names = L.TRACE_NAMES
    assert names[L.T_STATE:L.T_STATE + 6] == ("x", "y", "psi", "u", "v", "r")
    assert names[L.T_F:L.T_F + 4] == ("f1", "f2", "f3", "f4")
    assert names[L.T_MEAS:L.T_MEAS + 3] == ("x_meas", "y_meas", "psi_meas")
    assert OUTPUTS.names[:4] == ("f1", "f2", "f3", "f4")


def test_every_trace_column_holds_what_its_name_says():
    # Checked against quantities recomputed from other columns (or the
    # reference), so a column written at the wrong offset shows up.
    res = simulate("paper-circle", record_every=1)
    from bsrtrack.thrusters import wrench
    a = res.scenario.thrusters.a
    f = np.column_stack([res[f"f{i}"] for i in range(1, 5)])
    tu, tr = np.array([wrench(row, a) for row in f[:50]]).T
    np.testing.assert_allclose(res["tau_u"][:50], tu, atol=1e-12)
    np.testing.assert_allclose(res["tau_r"][:50], tr, atol=1e-12)
    np.testing.assert_allclose(res["e_d"], np.hypot(res["xr"] - res["x"], res["yr"] - res["y"]),
                               atol=1e-12)
    np.testing.assert_allclose(res["psi_r"], np.arctan2(res["vyr"], res["vxr"]), atol=1e-12)
    # Ideal camera and propellers: the measured pose is the state, the forces
    # delivered are those commanded.
    np.testing.assert_array_equal(res["x_meas"], res["x"])
    np.testing.assert_array_equal(res["y_meas"], res["y"])
    np.testing.assert_array_equal(res["f3_act"], res["f3"])
    np.testing.assert_allclose(res["t"], np.arange(len(res["t"])) * 0.02, atol=1e-12)
    # The ESO's position estimate follows the measured position (ZOH, wo = 8).
    assert np.max(np.abs(res["eso_x1"] - res["x"])) < 1e-3  # measured 5.1e-4 m
    def wrapped(a):
        return (a + np.pi) % (2 * np.pi) - np.pi
    # measured 0.092 rad (the TD lag)
    assert np.max(np.abs(wrapped(res["td_psi1"][-100:] - res["psi_d"][-100:]))) < 0.15
    # The unwrapped heading is the measured one on a continuous branch.
    np.testing.assert_allclose(wrapped(res["psi_unwrapped"] - res["psi_meas"]), 0.0, atol=1e-9)


def test_one_constant_name_means_one_offset_across_the_kernels():
    # (PID's KP was 0 and the ADRC's KP 4; now each table has its prefix.)
    import importlib
    import pkgutil

    import bsrtrack.kernels as kernels
    seen, clashes = {}, []
    for info in pkgutil.iter_modules(kernels.__path__):
        mod = importlib.import_module(f"bsrtrack.kernels.{info.name}")
        for name, value in vars(mod).items():
            if name.isupper() and type(value) is int:
                first = seen.setdefault(name, (info.name, value))
                if first[1] != value:
                    clashes.append(f"{name}: {first} vs {(info.name, value)}")
    assert clashes == []
    assert len(seen) > 200  # the check saw the tables' constants
