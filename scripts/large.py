"""The larger configuration as one DVC experiment (docs/results-large.md "The larger
configuration"): ``--rooms`` more seeded procedural training rooms (20 by default,
``room_100`` ... with seeds 100 ...) beside the default ones, whole rooms per split,
CNN2D and CNN5D trained until the validation loss stops improving, and the
exploration benchmark on the default held-out rooms.

Run from the project root on a reproduced default pipeline (its renders and samples
are reused; only the new rooms are rendered):

    .venv/bin/python scripts/large.py [--rooms 20] [--name large] [--dry]
                                      [--onpolicy ROOM ... [--onpolicy-model CNN2D]]
                                      [--set KEY=VALUE ...]
    make large

``--onpolicy ROOM ...`` adds the pipeline's first on-policy round (``onpolicy.rounds:
{r1: r0}``) in those training rooms only (``onpolicy.rooms``; every split of the
dataset needs some, as ``dataset.split_by: room`` puts a room's on-policy samples in
its split): the expert's and the larger CNN5D's runs there, mixed with the
neighbourhood samples, and CNN5D trained on the mix with the same recipe, explored as
``CNN5D@r1``. ``--onpolicy-model CNN2D`` makes the round CNN2D's instead
(``onpolicy.model`` and the second of ``onpolicy.first_policies``: the expert's and the
larger CNN2D's runs, CNN2D trained on the mix, explored as ``CNN2D@r1``). On a
workspace where the experiment without it ran, DVC's run cache restores every stage
before the round.

Calls only DVC: ``dvc exp run --temp -n NAME -S ...`` (a temporary copy of the
workspace; the workspace itself is left as it is), then ``dvc exp show`` lists it
with its metrics; ``dvc exp apply NAME`` brings its results into the workspace.
After the run, its results are read from the experiment (``dvc.api.read`` at its
commit) into ``--out`` (default ``eval/large``, tracked in git): ``summary.md`` and
``summary.json`` (the targets' figures: CNN2D's and CNN5D's final coverage and AUC over
OracleDepth2's, BaseGain's, test and unseen-room F1, epochs run, wall time), and the
experiment's exploration report, classification table, metrics and training histories.
``--export`` does only that, for an experiment already run (``--wall-s``: its wall
time, for the summary). ``--dry`` prints the command and the parameters it gives, and
checks them (``nbv.common.config.load_params``) without running anything. The last line
printed is one line of JSON: {"name", "wall_s", "overrides"}.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nbv.app.ablations import NO_ROUNDS  # noqa: E402
from nbv.common.config import load_params  # noqa: E402

BIN = os.path.dirname(sys.executable)  # the venv's dvc runs the stages, as in make
os.environ["PATH"] = f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"
os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

FIRST_SEED = 100
"""The new rooms' generator seeds: FIRST_SEED, FIRST_SEED + 1, ... (room_<seed>)."""

RECIPE = {
    "train.models": "[CNN2D,CNN5D]",
    "train.epochs": "10",
    "train.patience": "2",
    "train.select": "val_loss",
    "train.max_train_samples": "24000",
    "train.max_val_samples": "6000",
    "dataset.split_by": "room",
    "dataset.cap_per_class": "25000",
    "explore.strategies": "[Random,BaseGain,OracleDepth2,CNN2D,CNN5D]",
}
"""What the larger configuration changes besides the rooms: the two models of the
targets, the paper's SGD until the validation loss stops improving (2 epochs without a
lower one; kept epoch: the lowest loss; at most 10 epochs, about 30 min a model here), a
seeded 24,000-sample training subset (4x the default's) drawn from every training room,
whole rooms per split, at most 25,000 samples per class in the dataset (about 100,000:
all of 23 rooms would be about 450,000, some 14 GB in memory for a model's two
channels, and a dataset stage of many minutes for samples training never reads), and
the strategies the targets compare. No on-policy round unless ``--onpolicy`` (by
default it would run in every training room)."""


def overrides(raw: dict, n_rooms: int, onpolicy_rooms: list[str] | None = None,
              onpolicy_model: str = "CNN5D") -> list[str]:
    """The ``-S`` overrides, in order, for ``n_rooms`` new training rooms; with
    ``onpolicy_rooms`` one on-policy round in those rooms, ``onpolicy_model``'s (run
    beside the expert, trained on the mix, explored as ``<onpolicy_model>@r1``)."""
    new = [f"room_{FIRST_SEED + k}" for k in range(n_rooms)]
    clash = set(new) & (set(raw["rooms"]) | set(raw["scenes"]["procedural_rooms"]))
    if clash:
        raise SystemExit(f"error: params.yaml already has rooms {sorted(clash)}")
    rooms = [*raw["rooms"], *new]
    train = [*raw["dataset"]["train_rooms"], *new]
    out = [f"rooms=[{','.join(rooms)}]", f"dataset.train_rooms=[{','.join(train)}]",
           *(f"+scenes.procedural_rooms.{r}={{seed:{FIRST_SEED + k},shape:auto}}"
             for k, r in enumerate(new)),
           *(NO_ROUNDS if onpolicy_rooms is None else [])]
    recipe = dict(RECIPE)
    if onpolicy_rooms is not None:
        unknown = sorted(set(onpolicy_rooms) - set(train))
        if unknown:
            raise SystemExit(f"error: --onpolicy: {unknown} are not training rooms of the "
                             "larger configuration")
        if onpolicy_model not in MODELS:
            raise SystemExit(f"error: --onpolicy-model: {onpolicy_model!r} is not one of the "
                             f"larger configuration's models ({', '.join(MODELS)})")
        out += ["~onpolicy.rounds", "+onpolicy.rounds={r1:r0}",
                f"onpolicy.rooms=[{','.join(onpolicy_rooms)}]"]
        if onpolicy_model != raw["onpolicy"]["model"]:  # its own runs beside the expert's
            out += [f"onpolicy.model={onpolicy_model}",
                    f"onpolicy.first_policies=[OracleDepth2,{onpolicy_model}]"]
        recipe["explore.strategies"] = (recipe["explore.strategies"][:-1]
                                        + f",{onpolicy_model}@{ROUND}]")
    return out + [f"{k}={v}" for k, v in recipe.items()]


def check(overrides_: list[str]) -> None:
    """Apply the overrides to a copy of params.yaml as DVC does and load it (strict)."""
    from dvc.utils.hydra import apply_overrides

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "params.yaml"
        shutil.copy(ROOT / "params.yaml", path)
        apply_overrides(str(path), overrides_)
        load_params(path)


MODELS = ("CNN2D", "CNN5D")
ROUND = "r1"
ONPOLICY = tuple(f"{m}@{ROUND}" for m in MODELS)
"""The on-policy strategies an experiment may have explored (``--onpolicy-model``)."""
EXPORT = ("eval/exploration/metrics.json", "eval/exploration/findings.md",
          "eval/exploration/coverage.png", "eval/exploration/final.png",
          "eval/exploration/trajectories.png", "eval/classification/metrics.json",
          "eval/classification/table.md", "metrics/dataset.json",
          *(f"models/{m}/{f}" for m in MODELS for f in ("metrics.json", "history.csv")))
"""The experiment's files copied into ``--out`` (same relative paths)."""
EXPORT_ONPOLICY = tuple(f"models_onpolicy/{ROUND}/{m}/{f}"
                        for m in MODELS for f in ("metrics.json", "history.csv"))
"""Copied too when the experiment ran an on-policy round (``--onpolicy``)."""


def experiment_commit(name: str, baseline: str) -> str:
    """The commit of experiment ``name`` of the baseline commit ``baseline``."""
    ref = f"refs/exps/{baseline[:2]}/{baseline[2:]}/{name}"
    out = subprocess.run(["git", "rev-parse", "--verify", "-q", ref], cwd=ROOT,
                         capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"error: no experiment {name!r} of commit {baseline[:7]} ({ref}); "
                         "`dvc exp show` lists the experiments")
    return out.stdout.strip()


def summary(files: dict[str, bytes], wall_s: float | None) -> dict:
    """The targets' figures (issue 9's larger configuration) from the exported files
    (``CNN5D@r1`` or ``CNN2D@r1`` too when the experiment ran an on-policy round)."""
    report = json.loads(files["eval/exploration/metrics.json"])
    ex = report["strategies"]
    cl = json.loads(files["eval/classification/metrics.json"])
    od2 = ex["OracleDepth2"]
    out: dict = {"wall_s": wall_s, "runs_per_strategy": od2["runs"],
                 "revisits": report.get("quality", {}).get("revisits", "allow"),
                 "n_train": {}, "strategies": {}}
    for s in ("OracleDepth2", "BaseGain", "Random", *MODELS, *ONPOLICY):
        if s not in ex:
            continue
        e = ex[s]
        out["strategies"][s] = {
            "final": e["final_mean"], "final_std": e["final_std"], "auc": e["auc_mean"],
            "final_over_od2": round(e["final_mean"] / od2["final_mean"], 4),
            "auc_over_od2": round(e["auc_mean"] / od2["auc_mean"], 4),
            "revisit_share": e.get("revisit_share"),
            "onpolicy_accuracy": e.get("onpolicy_accuracy")}
    for m in MODELS:
        tm = json.loads(files[f"models/{m}/metrics.json"])
        out["strategies"][m].update(
            test_f1=round(cl["test"][m]["f1"], 4), unseen_f1=round(cl["unseen"]["models"][m]["f1"], 4),
            best_epoch=tm["best_epoch"], epochs_run=tm.get("epochs_run", tm["epochs"]),
            epochs=tm["epochs"], val_loss=round(tm["val_loss"], 4))
        out["n_train"][m] = tm["n_train"]
    out["targets_met"] = {m: out["strategies"][m]["final_over_od2"] >= 0.95
                          and out["strategies"][m]["auc_over_od2"] >= 0.95
                          for m in (*MODELS, *ONPOLICY) if m in out["strategies"]}
    return out


def summary_markdown(sm: dict, name: str, commit: str) -> str:
    wall = "-" if sm["wall_s"] is None else f"{sm['wall_s'] / 60:.1f} min"
    lines = [f"# The larger configuration (`{name}`, experiment commit {commit[:7]})", "",
             f"Wall time {wall} on the machine that ran it; {sm['runs_per_strategy']} runs "
             f"per strategy on the held-out rooms (`explore.revisits: "
             f"{sm['revisits']}`). Target: CNN2D and "
             "CNN5D each at least 0.95 of OracleDepth2's final coverage and of its AUC.", "",
             "| strategy | final coverage | / OD2 | AUC | / OD2 | revisit share | on-policy "
             "accuracy | test F1 | unseen F1 | epochs run (kept) | target |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    pct = lambda x: "-" if x is None else f"{100 * x:.0f}%"  # noqa: E731
    acc = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
    for s, e in sm["strategies"].items():
        learned = "test_f1" in e
        met = ("met" if sm["targets_met"][s] else "missed") if s in sm["targets_met"] else "-"
        lines.append(
            f"| {s} | {e['final']:.3f} ± {e['final_std']:.3f} | {e['final_over_od2']:.3f} | "
            f"{e['auc']:.3f} | {e['auc_over_od2']:.3f} | {pct(e['revisit_share'])} | "
            f"{acc(e['onpolicy_accuracy'])} | "
            + (f"{e['test_f1']:.3f} | {e['unseen_f1']:.3f} | {e['epochs_run']} "
               f"({e['best_epoch']}) | {met} |" if learned else f"- | - | - | {met} |"))
    return "\n".join(lines) + "\n"


def export(name: str, baseline: str, out_dir: Path, wall_s: float | None) -> dict:
    """Copy the experiment's EXPORT files into ``out_dir`` and write its summary."""
    import dvc.api
    from dvc.exceptions import PathMissingError

    commit = experiment_commit(name, baseline)
    files = {f: dvc.api.read(f, repo=str(ROOT), rev=commit, mode="rb") for f in EXPORT}
    for f in EXPORT_ONPOLICY:
        try:
            files[f] = dvc.api.read(f, repo=str(ROOT), rev=commit, mode="rb")
        except (FileNotFoundError, PathMissingError):  # no round, or another model's
            pass
    for rel, data in files.items():
        path = out_dir / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    sm = {"name": name, "baseline": baseline, "experiment_commit": commit,
          **summary(files, wall_s)}
    (out_dir / "summary.json").write_text(json.dumps(sm, indent=2) + "\n")
    (out_dir / "summary.md").write_text(summary_markdown(sm, name, commit))
    print((out_dir / "summary.md").read_text())
    return sm


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rooms", type=int, default=20, help="new procedural training rooms")
    p.add_argument("--name", default="large", help="the experiment's name")
    p.add_argument("--onpolicy", nargs="+", default=None, metavar="ROOM",
                   help="one on-policy round in these training rooms (CNN5D@r1)")
    p.add_argument("--onpolicy-model", default="CNN5D", choices=MODELS,
                   help="--onpolicy: the model the round runs and trains (default CNN5D)")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                   help="more -S overrides, applied last")
    p.add_argument("--dry", action="store_true", help="print and check; run nothing")
    p.add_argument("--out", type=Path, default=ROOT / "eval" / "large",
                   help="where the experiment's results are written")
    p.add_argument("--export", action="store_true",
                   help="only write the results of an experiment already run")
    p.add_argument("--baseline", default="HEAD",
                   help="--export: the commit the experiment was run from")
    p.add_argument("--wall-s", type=float, default=None, help="--export: its wall time")
    args = p.parse_args(argv)
    rev = lambda r: subprocess.run(["git", "rev-parse", r], cwd=ROOT, check=True,  # noqa: E731
                                   capture_output=True, text=True).stdout.strip()
    if args.export:
        export(args.name, rev(args.baseline), args.out, args.wall_s)
        return
    if args.rooms < 0:
        p.error("--rooms: must be >= 0")
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    sets = overrides(raw, args.rooms, args.onpolicy, args.onpolicy_model) + list(args.set)
    check(sets)
    cmd = ["dvc", "exp", "run", "--temp", "-n", args.name, *[a for o in sets for a in ("-S", o)]]
    print(" ".join(cmd), flush=True)
    wall = None
    if not args.dry:
        baseline = rev("HEAD")
        t0 = time.monotonic()
        out = subprocess.run([shutil.which("dvc") or "dvc", *cmd[1:]], cwd=ROOT)
        wall = round(time.monotonic() - t0, 1)
        if out.returncode:
            sys.exit(f"error: the experiment failed (exit {out.returncode}) after {wall} s")
        export(args.name, baseline, args.out, wall)
    print(json.dumps({"name": args.name, "wall_s": wall, "overrides": sets}))


if __name__ == "__main__":
    main()
