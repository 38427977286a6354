"""Shared check: every JSON file under a folder is strict JSON (RFC 8259)."""

import json
from pathlib import Path


def _refuse(constant):
    raise AssertionError(f"bare {constant} is not JSON")


def assert_strict_json(folder):
    """``json.load`` with ``parse_constant`` refusing NaN/Infinity passes for every
    ``*.json`` under ``folder``; returns how many files were checked."""
    files = sorted(Path(folder).rglob("*.json"))
    for f in files:
        with open(f, encoding="utf-8") as fh:
            try:
                json.load(fh, parse_constant=_refuse)
            except AssertionError as exc:
                raise AssertionError(f"{f}: {exc}") from None
    return len(files)
