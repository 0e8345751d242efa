"""The small results `dvc exp show` compares are tracked in git, not ignored (cache: false)."""

from __future__ import annotations

import subprocess

import yaml

from .conftest import ROOT


def _uncached_results():
    doc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    found = []
    for name, stage in doc["stages"].items():
        body = stage.get("do", stage)
        for kind in ("metrics", "plots", "outs"):
            for entry in body.get(kind, []):
                if isinstance(entry, dict):
                    (path, opts), = entry.items()
                    if opts and opts.get("cache") is False:
                        found.append((name, kind, path))
    return found


def test_every_metric_and_plot_is_uncached():
    doc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    for name, stage in doc["stages"].items():
        body = stage.get("do", stage)
        for kind in ("metrics", "plots"):
            for entry in body.get(kind, []):
                path, opts = next(iter(entry.items())) if isinstance(entry, dict) else (entry, {})
                assert opts and opts.get("cache") is False, f"stage {name}: {kind} {path} is cached"


def test_uncached_results_are_not_git_ignored():
    paths = [p for _, _, p in _uncached_results()]
    assert "eval/exploration/metrics.json" in paths and "metrics/dataset.json" in paths
    # the models' best-epoch metrics and training curves, so that dvc metrics diff and
    # dvc exp show compare every metric (the models themselves stay in DVC's cache)
    assert {"metrics/train/${item}/metrics.json", "metrics/train/${item}/history.csv",
            "metrics/train_onpolicy/${key}/metrics.json"} <= set(paths)
    res = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.stdout.strip() == "", f"git ignores results dvc exp show compares:\n{res.stdout}"
