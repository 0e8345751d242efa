"""Training-seed benchmark: the learned exploration figures over several training seeds
(issue 9: "report every learned figure over at least three training seeds").

From the data a reproduced pipeline already holds (``data/dataset``, ``data/scenes``,
``data/renders``, ``data/samples``), for each replicate k of ``--seeds`` it trains every
model of ``--models`` with ``train.seed: k`` (replicate 0 can reuse the pipeline's own
``models/`` with ``--reuse-0``), then runs the ``explore`` stage on the held-out rooms
(``explore.rooms`` x ``explore.starts``) for those models, under each revisit rule of
``--revisits``; the seed-free strategies of ``--baselines`` (OracleDepth2, BaseGain, ...)
run once, with replicate 0. Every stage is ``python -m stages.<stage>`` with the
project's ``params.yaml`` otherwise unchanged, in a scratch folder.

Reported per (revisit rule, strategy): final coverage and AUC (mean coverage over the
run's 151 values), each the mean over the runs of one seed, then the mean and the
standard deviation of that over the seeds; beside them the ratio to OracleDepth2's.
And per pair (``--pairs A-B``, default every model against the first): the paired
difference A - B over the same room and start, per seed its mean and standard error,
and over the seeds the mean and how many seeds agree in sign and lie beyond twice their
paired standard error ("survives": all of them do).

Writes ``--out``/``seeds.md`` and ``--out``/``seeds.json`` and ends with that JSON on
one line.

    .venv/bin/python bench/seeds.py [--models CNN2D CNN5D] [--seeds 0 1 2] [--reuse-0]
        [--revisits allow avoid] [--baselines OracleDepth2 BaseGain] [--jobs 2]
        [--out eval/seeds]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from _stage import ROOT, stage  # bench/, the script's folder


def write_params(path: Path, **sections) -> Path:
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    for dotted, value in sections.items():
        section, key = dotted.split("__")
        raw[section][key] = value
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def runs_of(coverage_csv: Path) -> dict[str, dict[tuple[str, int], tuple[float, float]]]:
    """{strategy: {(room, start): (final coverage, AUC)}} of an explore coverage.csv."""
    curves: dict[tuple[str, str, int], list[float]] = {}
    with coverage_csv.open() as f:
        for row in csv.DictReader(f):
            curves.setdefault((row["strategy"], row["room"], int(row["start"])), []).append(
                float(row["coverage"]))
    out: dict[str, dict] = {}
    for (s, room, start), cov in curves.items():
        out.setdefault(s, {})[(room, start)] = (cov[-1], float(np.mean(cov)))
    return out


def se(x: np.ndarray) -> float:
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", default=["CNN2D", "CNN5D"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--reuse-0", action="store_true",
                    help="replicate 0: the pipeline's models/ (trained at train.seed 0)")
    ap.add_argument("--revisits", nargs="+", default=["allow"], choices=["allow", "avoid"])
    ap.add_argument("--baselines", nargs="*", default=["OracleDepth2", "BaseGain"])
    ap.add_argument("--pairs", nargs="*", default=None, help="A-B pairs (default: each "
                    "model and baseline against the first model)")
    ap.add_argument("--jobs", type=int, default=2, help="explore.jobs")
    ap.add_argument("--out", type=Path, default=ROOT / "eval" / "seeds")
    args = ap.parse_args()
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    if raw["train"]["seed"] != 0:
        raise SystemExit("params.yaml: train.seed must be 0 here (the replicates are "
                         "--seeds)")
    t_start, load0 = time.perf_counter(), os.getloadavg()[0]
    seconds: dict[str, float] = {"train": 0.0, "explore": 0.0}
    runs: dict[str, dict[str, dict[int, dict]]] = {r: {} for r in args.revisits}
    data = {k: str(ROOT / "data" / k) for k in ("dataset", "scenes", "renders", "samples")}
    with tempfile.TemporaryDirectory(prefix="nbv-seeds-") as tmp:
        tmp = Path(tmp)
        (tmp / "none").mkdir()
        for k in args.seeds:
            models_dir = ROOT / "models" if (k == 0 and args.reuse_0) else tmp / f"models_{k}"
            p = write_params(tmp / f"params_{k}.yaml", train__seed=k,
                             train__models=list(args.models),
                             onpolicy__first_policies=["OracleDepth2"])
            if models_dir != ROOT / "models":
                for m in args.models:
                    seconds["train"] += stage("train", "--params", str(p), "--model", m,
                                              "--dataset", data["dataset"], "--out",
                                              str(models_dir / m))
                    print(f"seed {k}: {m} trained ({seconds['train']:.0f} s of training so "
                          "far)", flush=True)
            for rule in args.revisits:
                strategies = list(args.models) + (list(args.baselines) if k == args.seeds[0]
                                                  else [])
                pe = write_params(tmp / f"params_{k}_{rule}.yaml", train__seed=k,
                                  train__models=list(args.models),
                                  onpolicy__first_policies=["OracleDepth2"],
                                  explore__strategies=strategies, explore__revisits=rule,
                                  explore__jobs=args.jobs, explore__ours=None)
                out = tmp / f"explore_{k}_{rule}"
                seconds["explore"] += stage(
                    "explore", "--params", str(pe), "--scenes", data["scenes"], "--renders",
                    data["renders"], "--samples", data["samples"], "--models", str(models_dir),
                    "--models-onpolicy", str(tmp / "none"), "--out", str(out))
                for s, r in runs_of(out / "coverage.csv").items():
                    runs[rule].setdefault(s, {})[k] = r
                print(f"seed {k}: explore under revisits {rule} done "
                      f"({seconds['explore']:.0f} s of exploring so far)", flush=True)

    pairs = [tuple(p.split("-", 1)) for p in args.pairs] if args.pairs else [
        (s, args.models[0]) for s in [*args.models[1:], *args.baselines]]
    result: dict = {"models": args.models, "seeds": args.seeds, "revisits": {},
                    "seconds": {k: round(v, 1) for k, v in seconds.items()}}
    lines = [f"# Learned exploration over training seeds {args.seeds}", "",
             f"Rooms {', '.join(raw['explore']['rooms'])} x starts {raw['explore']['starts']}; "
             f"models {', '.join(args.models)} trained with `train.seed` in {args.seeds} "
             f"({'replicate 0: the pipeline models' if args.reuse_0 else 'all retrained'}); "
             f"baselines once. Per strategy: the mean over the runs of each seed, then "
             f"mean ± standard deviation over the seeds.", ""]
    for rule in args.revisits:
        R = runs[rule]
        od2 = R.get("OracleDepth2", {})
        od2_final = (np.mean([v[0] for v in next(iter(od2.values())).values()])
                     if od2 else float("nan"))
        od2_auc = (np.mean([v[1] for v in next(iter(od2.values())).values()])
                   if od2 else float("nan"))
        block: dict = {"strategies": {}, "pairs": {}}
        lines += [f"## `explore.revisits: {rule}`", "",
                  "| strategy | seeds | runs | final coverage | / OracleDepth2 | AUC "
                  "| / OracleDepth2 |", "|---|---|---|---|---|---|---|"]
        for s, per_seed in R.items():
            finals = np.array([np.mean([v[0] for v in r.values()]) for r in per_seed.values()])
            aucs = np.array([np.mean([v[1] for v in r.values()]) for r in per_seed.values()])
            n_runs = len(next(iter(per_seed.values())))
            sd = (lambda x: float(x.std(ddof=1)) if len(x) > 1 else 0.0)  # noqa: E731
            block["strategies"][s] = {
                "seeds": len(per_seed), "runs_per_seed": n_runs,
                "final_mean": round(float(finals.mean()), 4), "final_sd": round(sd(finals), 4),
                "auc_mean": round(float(aucs.mean()), 4), "auc_sd": round(sd(aucs), 4),
                "final_over_od2": round(float(finals.mean() / od2_final), 4),
                "auc_over_od2": round(float(aucs.mean() / od2_auc), 4),
                "final_per_seed": [round(float(x), 4) for x in finals]}
            b = block["strategies"][s]
            lines.append(f"| {s} | {len(per_seed)} | {n_runs} | {b['final_mean']:.3f} ± "
                         f"{b['final_sd']:.3f} | {b['final_over_od2']:.3f} | "
                         f"{b['auc_mean']:.3f} ± {b['auc_sd']:.3f} | {b['auc_over_od2']:.3f} |")
        lines += ["", "Paired differences A - B over the same rooms and starts (per seed: mean "
                  "± paired standard error; a baseline is paired with each seed of the "
                  "model). Survives: every seed has the same sign and lies beyond twice its "
                  "standard error.", "",
                  "| A - B | final: per seed | final: survives | AUC: per seed | AUC: survives |",
                  "|---|---|---|---|---|"]
        for a, b in pairs:
            if a not in R or b not in R:
                continue
            per = {"final": [], "auc": []}
            for k in sorted(set(R[a]) | set(R[b])):  # a baseline's one seed serves them all
                ra, rb = (R[x].get(k, next(iter(R[x].values()))) for x in (a, b))
                keys = sorted(set(ra) & set(rb))
                for i, name in enumerate(("final", "auc")):
                    d = np.array([ra[key][i] - rb[key][i] for key in keys])
                    per[name].append((float(d.mean()), se(d)))
            entry = {}
            for name, vals in per.items():
                signs = {np.sign(m) for m, _ in vals}
                entry[name] = {"per_seed": [[round(m, 4), round(s, 4)] for m, s in vals],
                               "mean": round(float(np.mean([m for m, _ in vals])), 4),
                               "survives": len(signs) == 1 and all(abs(m) > 2 * s
                                                                   for m, s in vals)}
            block["pairs"][f"{a}-{b}"] = entry
            fmt = lambda v: ", ".join(f"{m:+.3f} ± {s:.3f}" for m, s in v)  # noqa: E731
            lines.append(f"| {a} - {b} | {fmt(entry['final']['per_seed'])} | "
                         f"{'yes' if entry['final']['survives'] else 'no'} | "
                         f"{fmt(entry['auc']['per_seed'])} | "
                         f"{'yes' if entry['auc']['survives'] else 'no'} |")
        lines.append("")
        result["revisits"][rule] = block
    result["wall_s"] = round(time.perf_counter() - t_start, 1)
    result["load_avg_1min"] = [round(load0, 2), round(os.getloadavg()[0], 2)]
    lines.append(f"Wall time {result['wall_s']:.0f} s (training {seconds['train']:.0f} s, "
                 f"exploring {seconds['explore']:.0f} s); load average "
                 f"{result['load_avg_1min'][0]} at the start, {result['load_avg_1min'][1]} at "
                 "the end.")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "seeds.md").write_text("\n".join(lines) + "\n")
    (args.out / "seeds.json").write_text(json.dumps(result, indent=2) + "\n")
    print("\n".join(lines))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
