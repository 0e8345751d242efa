"""``make smoke`` (scripts/smoke.py): the tiny project end to end, and the guide it
prints names outputs that exist and commands that work."""

from __future__ import annotations

import json
import re
import sys

import pytest

from .conftest import ROOT
from .tiny_project import run

pytestmark = pytest.mark.e2e


def test_smoke_runs_end_to_end_and_its_guide_holds(tmp_path):
    work = tmp_path / "smoke"
    out = run([sys.executable, str(ROOT / "scripts" / "smoke.py"), "--out", str(work)], ROOT).stdout
    assert "ran end to end in" in out and str(work) in out
    for rel in re.findall(r"^  (eval/\S+|data/dataset)", out, re.M):
        assert (work / rel).exists(), rel
    metrics = json.loads(run(["dvc", "metrics", "show", "--json"], work).stdout)
    (rev,) = metrics.values()
    files = rev["data"]
    assert "eval/exploration/metrics.json" in files and "metrics/dataset.json" in files
    shard = re.search(r"nbv inspect (\S+)", out).group(1)
    shown = run([sys.executable, "-m", "nbv.app.cli", "inspect", shard], work).stdout
    assert "samples" in shown
    assert run(["git", "status", "--porcelain"], work).stdout == ""  # repro committed
