"""Strict JSON (no bare NaN/Infinity) in every file and message, and the
encoding of non-finite values read back exactly."""

import json
import math

import numpy as np
import pytest
from strict_json_check import assert_strict_json

import bsrtrack
from bsrtrack.io import atomic_write_json, json_dumps, json_loads, read_json, strict_json


def test_non_finite_values_are_null_and_listed_by_pointer():
    doc = {"a": math.nan, "b": [1.0, math.inf, np.float32(2.5)], "c": {"x/y~z": -math.inf},
           "absent": None, "n": np.int64(7), "flag": np.bool_(True), "t": (1, 2)}
    text = json_dumps(doc)
    raw = json.loads(text, parse_constant=lambda c: 1 / 0)
    assert raw["a"] is None and raw["b"][1] is None and raw["c"]["x/y~z"] is None
    assert raw["absent"] is None and raw["n"] == 7 and type(raw["n"]) is int
    assert raw["flag"] is True and raw["t"] == [1, 2]
    assert raw["nonfinite"] == ["/a=NaN", "/b/1=Infinity", "/c/x~1y~0z=-Infinity"]
    back = json_loads(text)
    assert math.isnan(back["a"]) and back["b"] == [1.0, math.inf, 2.5]
    assert back["c"]["x/y~z"] == -math.inf and back["absent"] is None and "nonfinite" not in back


def test_finite_documents_have_no_list_and_bad_documents_are_refused():
    assert strict_json({"a": 1.5, "b": [None]}) == {"a": 1.5, "b": [None]}
    with pytest.raises(ValueError, match="must be an object"):
        strict_json([math.nan])
    with pytest.raises(ValueError, match="already has"):
        strict_json({"nonfinite": [], "x": math.nan})
    with pytest.raises(TypeError, match="at /x"):
        strict_json({"x": object()})


def test_read_json_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"a": 1, "nonfinite": ["/a=Huge"]}')
    with pytest.raises(bsrtrack.BsrtrackError, match="malformed 'nonfinite' entry") as e:
        read_json(bad)
    assert "\n" not in str(e.value)
    with pytest.raises(bsrtrack.BsrtrackError, match="cannot read"):
        read_json(tmp_path / "none.json")


def test_earlier_bare_nan_files_still_read(tmp_path):
    old = tmp_path / "old.json"
    old.write_text('{"a": NaN}')
    assert math.isnan(read_json(old)["a"])
    atomic_write_json(tmp_path / "new" / "new.json", read_json(old))
    assert assert_strict_json(tmp_path / "new") == 1
    with pytest.raises(AssertionError, match="bare NaN"):
        assert_strict_json(tmp_path)
