"""A round's recipe chosen on the validation rooms: variants of one on-policy round's
training, each trained on the round's own aggregated dataset over several training
seeds and explored from the starts of the validation rooms (docs/results-benchmark.md,
"Choosing a round's recipe on validation").

    .venv/bin/python scripts/round_variants.py [--round r1] [--seeds 0 1 2]
                                               [--variants recipe warm ...]
                                               [--out eval/benchmark/round_variants]

Run it where a benchmark experiment's outputs are (``dvc exp apply benchmark-s0`` then
``dvc checkout``, or after ``scripts/benchmark.py --workspace``): it reads the round's
mixed dataset (``data/dataset_onpolicy/<round>``), the previous round's models
(``models_onpolicy/<previous>``, the warm starts), the paper-recipe models (``models/``)
and the validation rooms' scenes, renders and samples, and changes none of them. Each
variant (``VARIANTS``) is the benchmark's recipe with one thing changed: the model
(``CNN5DVisits``), the start (warm, from the previous round's weights), the budget or the
optimiser (``onpolicy.train``), the target, or which policies' states it learns from
(the expert's trajectories against the learner's own states: ``first_policies``). A
variant trains with the training seeds' model seeds (``train.seed``, as the benchmark's
experiments) on the same data: the spread it reports is the training's, not the
data's. Written into ``--out``: ``results.json`` (per variant and seed: the training's
validation-split accuracy and loss, the validation rooms' mean final coverage, AUC and
revisit share; over seeds: mean and standard deviation; each variant minus ``recipe``
paired over the same (seed, room, start) runs, its standard error clustered by room)
and ``table.md``. The trained models go to ``--models`` (not tracked). The last line
printed is one line of JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))
os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

from benchmark import paired_over_seeds  # noqa: E402

from nbv.common.config import load_params  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Variant:
    """One change to the round's recipe (module docstring)."""

    what: str
    """What it changes, for the table."""
    model: str | None = None
    """The model trained (None: ``onpolicy.model``)."""
    warm: bool = False
    """From the previous round's weights (``onpolicy.warm_start``)."""
    train: dict = dataclasses.field(default_factory=dict)
    """Overrides of the ``train`` section (``onpolicy.train``, and the target's keys)."""
    policies: tuple[str, ...] | None = None
    """The on-policy states kept: of these policies only (None: every policy's)."""


VARIANTS = {
    "recipe": Variant("the benchmark's recipe (from scratch, 5 epochs of 6,000 draws, SGD)"),
    "warm": Variant("from the previous round's weights", warm=True),
    "warm_x4": Variant("warm, 10 epochs of 12,000 draws (4x the steps)", warm=True,
                       train={"epochs": 10, "max_train_samples": 12000}),
    "scratch_x4": Variant("10 epochs of 12,000 draws (4x the steps)",
                          train={"epochs": 10, "max_train_samples": 12000}),
    "adam": Variant("Adam at lr 1e-3", train={"optimizer": "adam"}),
    "warm_adam": Variant("warm, Adam at lr 1e-4", warm=True,
                         train={"optimizer": "adam", "lr": 1e-4}),
    "hard": Variant("hard targets: the label (the best value where every gain is 0)",
                    train={"target": "hard"}),
    "soft": Variant("soft targets of the OracleDepth2 gains (soft_temperature 0.25)",
                    train={"target": "soft"}),
    "value_sharp": Variant("value targets at soft_temperature 0.05", train={"soft_temperature": 0.05}),
    "expert_only": Variant("the expert's states only (first_policies: [OracleDepth2])",
                           policies=("OracleDepth2",)),
    "learner_only": Variant("the learner's states only (first_policies: [CNN5D])",
                            policies=("CNN5D@r0",)),
    "visits": Variant("CNN5DVisits (the visited views as a sixth channel)", model="CNN5DVisits"),
}
"""The variants; ``recipe`` is the reference every other is paired with."""
REFERENCE = "recipe"


def weights_kept(source: np.ndarray, label: np.ndarray, policy: np.ndarray, names: list[str],
                 keep: set[str] | None, share: float) -> np.ndarray:
    """Sampling weights (``nbv.learn.mix.sampling_weights``) of a split whose on-policy
    states (``source`` 1) of a policy outside ``keep`` weigh 0 (None: every policy's).
    ``policy``: each sample's index into ``names`` (-1: a neighbourhood sample)."""
    from nbv.learn.mix import sampling_weights

    if keep is None:
        return sampling_weights(source, label, share)
    ok = np.array([n in keep for n in names] + [True])  # index -1: a neighbourhood sample
    kept = (np.asarray(source) == 0) | ok[np.asarray(policy).astype(np.int64)]
    w = np.zeros(len(kept))
    w[kept] = sampling_weights(np.asarray(source)[kept], np.asarray(label)[kept], share)
    return w


def split_provenance(dataset: Path, split: str) -> tuple[dict[str, np.ndarray], list[str]]:
    """A mixed dataset's split: its samples' ``source``, ``label`` and ``policy`` and its
    policies' names (``<round>/<policy>``), read once for every variant."""
    from nbv.learn.inputs import find_shards
    from nbv.learn.shards import load_shards, read_attrs

    paths = find_shards(dataset, split)
    arrays, _ = load_shards(paths, ["source", "label", "policy"])
    names = read_attrs(paths[0])["policies"]
    return arrays, names.split(",") if isinstance(names, str) else [str(n) for n in names]


def kept_weights(provenance: tuple[dict[str, np.ndarray], list[str]], share: float,
                 policies: tuple[str, ...] | None, round_name: str, where: Path) -> np.ndarray:
    """``weights_kept`` of a split's ``split_provenance`` (``where``: its dataset, for the
    error of a policy the round lacks)."""
    arrays, names = provenance
    keep = None if policies is None else {f"{round_name}/{p}" for p in policies}
    if keep is not None and keep - set(names):
        sys.exit(f"error: {where}: no on-policy states of {sorted(keep - set(names))} "
                 f"(the round's policies: {', '.join(names)})")
    return weights_kept(arrays["source"], arrays["label"], arrays["policy"], names, keep, share)


def train_variants(params, round_name: str, previous: str, names: list[str], seeds: list[int],
                   models_dir: Path) -> dict:
    """Train every (variant, seed) into ``models_dir/<variant>-s<seed>/<model>/``;
    {(variant, seed): metrics}."""
    from nbv.common import design
    from nbv.learn.checkpoint import check_settings, load_trained
    from nbv.learn.inputs import open_split
    from nbv.learn.mix import split_values
    from nbv.learn.predict import model_seed
    from nbv.learn.train import train_model

    settings = design.data_settings(params.samples)
    dataset = Path("data/dataset_onpolicy") / round_name
    values = tuple(split_values(dataset, s) for s in ("train", "val"))
    provenance = tuple(split_provenance(dataset, s) for s in ("train", "val"))
    data: dict[str, tuple] = {}
    out = {}
    for name in names:
        v = VARIANTS[name]
        model = v.model or params.onpolicy.model
        if model not in data:
            data.clear()  # one model's inputs in memory at a time
            data[model] = tuple(open_split(dataset, s, model, params.base.depth_max_m, settings,
                                           params.train.partition) for s in ("train", "val"))
        weights = tuple(kept_weights(p, params.onpolicy.share, v.policies, round_name, dataset)
                        for p in provenance)
        init = None
        if v.warm:
            folder = Path("models_onpolicy") / previous / model
            if not folder.is_dir():
                folder = Path("models") / model  # round 1 of a model first_policies lacks
            init = load_trained(folder, model)
            check_settings(init, settings, params.train.partition)
        for seed in seeds:
            cfg = dataclasses.replace(params.round_train, seed=seed, **v.train)
            t0 = time.perf_counter()
            m = train_model(model, *data[model], cfg, models_dir / f"{name}-s{seed}" / model,
                            model_seed(params.base.seed, model, seed), progress=False,
                            data_settings=settings, weights=weights, values=values, init=init)
            out[(name, seed)] = m
            print(f"{name} seed {seed}: {model} best epoch {m['best_epoch']}/{m['epochs']}, "
                  f"val acc {m['val_acc']:.3f}, loss {m['val_loss']:.3f} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return out


def explore_variants(params, names: list[str], seeds: list[int], models_dir: Path) -> dict:
    """Every (variant, seed) model from every start of every validation room:
    {seed: {(variant, room, start): (final, auc, revisit share)}}."""
    import torch

    from nbv.common import design
    from nbv.explore.room import load_room
    from nbv.explore.simulate import run_room
    from nbv.explore.strategies import build_strategies

    torch.set_num_threads(1)
    cfg = params.explore
    if not cfg.validation_rooms:
        sys.exit("error: explore.validation_rooms is empty: the variants are chosen on them")
    label = {}
    for name in names:
        model = VARIANTS[name].model or params.onpolicy.model
        for seed in seeds:
            label[f"{model}@{name}-s{seed}"] = (name, seed)
    strategies, skipped = build_strategies(list(label), cfg, "models", None,
                                           partition=params.train.partition,
                                           data_settings=design.data_settings(params.samples),
                                           onpolicy_dir=models_dir)
    if skipped:
        sys.exit(f"error: {skipped}")
    runs: dict[int, dict] = {s: {} for s in seeds}
    for room_name in cfg.validation_rooms:
        t0 = time.perf_counter()
        room = load_room(room_name, Path("data/scenes") / room_name,
                         Path("data/renders") / room_name, Path("data/samples") / room_name,
                         params.base, params.samples, cfg.workers)
        for e in run_room(room, strategies, cfg.starts, cfg.steps, params.base.seed,
                          cfg.workers, revisits=cfg.revisits):
            name, seed = label[e.strategy]
            runs[seed][(name, room_name, e.start)] = (e.final, e.auc, float(e.revisit.mean()))
        print(f"{room_name}: {len(strategies)} models x {len(cfg.starts)} starts "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return runs


def summarise(names: list[str], seeds: list[int], trained: dict, runs: dict,
              kinds: dict[str, str]) -> dict:
    """The figures of ``results.json`` (module docstring)."""
    from nbv.explore.simulate import POOLED

    per = {}
    for name in names:
        rows = {}
        for seed in seeds:
            mine = [v for (n, _, _), v in runs[seed].items() if n == name]
            m = trained[(name, seed)]
            rows[str(seed)] = {"final": round(float(np.mean([v[0] for v in mine])), 6),
                               "auc": round(float(np.mean([v[1] for v in mine])), 6),
                               "revisits": round(float(np.mean([v[2] for v in mine])), 6),
                               "val_acc": round(float(m["val_acc"]), 6),
                               "val_loss": round(float(m["val_loss"]), 6),
                               "best_epoch": m["best_epoch"], "runs": len(mine)}
        e = {"what": VARIANTS[name].what, "seeds": rows}
        for k in ("final", "auc", "revisits", "val_acc"):
            xs = [r[k] for r in rows.values()]
            e[f"{k}_mean"] = round(float(np.mean(xs)), 6)
            e[f"{k}_std"] = round(float(np.std(xs, ddof=1)), 6) if len(xs) > 1 else None
        if name != REFERENCE and REFERENCE in names:
            two = {str(s): {k: v[:2] for k, v in runs[s].items()} for s in seeds}
            paired = paired_over_seeds(two, {str(s): name for s in seeds}, kinds,
                                       against=(REFERENCE,))
            e["minus_recipe"] = paired[POOLED][REFERENCE]
        per[name] = e
    best = max(names, key=lambda n: per[n]["auc_mean"])
    return {"variants": per, "chosen": best, "chosen_on": "validation", "seeds": seeds,
            "reference": REFERENCE}


def table_markdown(res: dict, context: dict) -> str:
    """``table.md``: one row per variant, best mean validation AUC first."""
    lines = ["# A round's recipe on the validation rooms", "",
             f"Round {context['round']}'s variants, each trained on that round's aggregated "
             f"dataset ({context['dataset_note']}) with training seeds "
             f"{', '.join(map(str, res['seeds']))}, explored from the {context['starts']} "
             f"starts of the {context['rooms']} validation rooms ({context['steps']} moves, "
             f"revisits {context['revisits']}). Mean ± standard deviation over seeds of each "
             "seed's mean; minus recipe: paired over the same (seed, room, start) runs, ± the "
             "standard error clustered by room. Chosen on validation: "
             f"**{res['chosen']}**.", "",
             "| variant | what | validation AUC | final coverage | revisits | split accuracy "
             "| AUC minus recipe |", "|---|---|---|---|---|---|---|"]

    def pm(e, k):
        return (f"{e[f'{k}_mean']:.3f}" if e[f"{k}_std"] is None
                else f"{e[f'{k}_mean']:.3f} ± {e[f'{k}_std']:.3f}")

    order = sorted(res["variants"], key=lambda n: -res["variants"][n]["auc_mean"])
    for n in order:
        e = res["variants"][n]
        d = e.get("minus_recipe")
        diff = "" if d is None else f"{d['auc_mean']:+.3f} ± {d['auc_se_rooms']:.3f}"
        lines.append(f"| {n} | {e['what']} | {pm(e, 'auc')} | {pm(e, 'final')} | "
                     f"{e['revisits_mean']:.0%} | {pm(e, 'val_acc')} | {diff} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--round", default="r1", help="the on-policy round (onpolicy.rounds)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                   help="training seeds (train.seed)")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--params", default="params.yaml")
    p.add_argument("--out", type=Path, default=ROOT / "eval" / "benchmark" / "round_variants")
    p.add_argument("--models", type=Path, default=Path("models_round_variants"),
                   help="where the variants' models go (not tracked)")
    args = p.parse_args(argv)
    params = load_params(args.params)
    if args.round not in params.onpolicy.rounds:
        sys.exit(f"error: --round {args.round!r} is not in onpolicy.rounds "
                 f"({', '.join(params.onpolicy.rounds)})")
    names = list(dict.fromkeys([REFERENCE, *args.variants]))
    t0 = time.perf_counter()
    trained = train_variants(params, args.round, params.onpolicy.rounds[args.round], names,
                             args.seeds, args.models)
    runs = explore_variants(params, names, args.seeds, args.models)
    kinds = {r: params.explore.room_kind(r, params.scenes) for r in params.explore.validation_rooms}
    res = summarise(names, args.seeds, trained, runs, kinds)
    manifest = json.loads(Path(f"metrics/dataset_onpolicy/{args.round}.json").read_text())
    context = {"round": args.round, "rooms": len(params.explore.validation_rooms),
               "starts": len(params.explore.starts), "steps": params.explore.steps,
               "revisits": params.explore.revisits,
               "dataset_note": f"{manifest['counts']['train']['total']:,} train samples, "
                               f"the data of base.seed {params.base.seed} and train.seed "
                               f"{params.train.seed}"}
    res.update(context=context, seconds=round(time.perf_counter() - t0))
    args.out.mkdir(parents=True, exist_ok=True)
    from nbv.common.io import atomic_path, write_json

    write_json(args.out / "results.json", res)
    with atomic_path(args.out / "table.md") as tmp:
        tmp.write_text(table_markdown(res, context))
    print(table_markdown(res, context))
    print(json.dumps({"chosen": res["chosen"], "seconds": res["seconds"],
                      **{n: res["variants"][n]["auc_mean"] for n in names}}))


if __name__ == "__main__":
    main()
