"""``make bench-quick`` (bench/quick.py) runs and reports a ratio for every stage."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from .conftest import ROOT

pytestmark = pytest.mark.e2e


def test_bench_quick_reports_every_stage_against_its_reference():
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "quick.py"),
                          "--reference-samples", "3", "--train-steps", "2"],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert set(result["ratios"]) == {"render", "samples", "utility_map", "train", "decision"}
    assert all(v > 0 for v in result["ratios"].values()), result
    # the fast paths are the fast ones: a ratio below 1 would mean the reference won
    assert result["ratios"]["samples"] > 1 and result["ratios"]["utility_map"] > 1, result
