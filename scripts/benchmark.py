"""The exploration benchmark that can tell (docs/results-benchmark.md): rooms of three
kinds in three sets, DAgger's aggregate over three on-policy rounds with value targets,
and "ours" chosen on the validation rooms, as one DVC experiment per training seed.

    .venv/bin/python scripts/benchmark.py [--seeds 0 [1 2]] [--name benchmark] [--temp]
                                          [--dry] [--set KEY=VALUE ...]
    .venv/bin/python scripts/benchmark.py --export [--seeds 0 1 2] [--baseline REV]
    make benchmark [SEEDS="0 1 2"]

The rooms (all seeded, none in two sets):

* training: the default room_000 to room_002 and six more procedural rooms
  (``room_100`` ... ``room_105``): single rooms only, so every house kind below is a kind
  the models never trained on (the leave-one-kind-out score);
* validation: three procedural rooms (``room_300`` ...) and the rooms of one procedural
  house (``house_410``, at most four);
* test: fifteen procedural rooms (the default room_003 to room_005 and ``room_200`` ...
  ``room_211``, rect and L), the rooms of three procedural houses (``house_400`` ..., at most four
  each)
  and the MORSE apartment taken as a house (``morse_house``, ``centres: auto``).

A house's rooms are its proposed capture centres, counted here before the experiment
runs (``nbv.scenes.procedural_houses``, ``nbv.scenes.houses``: the houses stages' own
functions), so the configuration lists exactly the rooms the stages will write.

The recipe (``RECIPES``, ``--recipe``): the paper-recipe CNNDepth (CombGain's), CNN5D
and CNN5DVisits (CNN5D with the visited views as a sixth channel); three on-policy
rounds of CNN5D (``{r1: r0, r2: r1, r3: r2}``) with DAgger's aggregate
(``onpolicy.aggregate: all``: every sample kept, ``onpolicy.share`` a sampling weight)
and the expert mixed into the learner's runs at beta_r = 0.5 ** (r - 1); the rounds'
targets: ``soft`` (the default, chosen on the validation rooms by
``scripts/round_variants.py``): soft targets of the OracleDepth2 gains for the rounds'
models only (``onpolicy.train: {target: soft}``); ``value``: value targets over 10
moves (``train.target: value``, ``train.value_horizon: 10``), the first three-seed
run's. Every hand-made strategy and every learned model is explored on the validation
and the test rooms, ``explore.ours: null`` chosen on validation
(``quality.ours_chosen_on: validation``). A recipe's experiments are
``RECIPE_NAMES[recipe]-s<seed>`` and its results ``eval/benchmark/<recipe>/``.

``--seeds``: one experiment per training seed (``train.seed``: the weights, dropout,
shuffles and the on-policy start views), named ``<name>-s<seed>``; DVC's run cache
keeps what the seeds share (the rooms, the datasets). Each runs in a temporary copy of
the workspace (``dvc exp run --temp``: the workspace is left as it is);
``--workspace`` runs in the workspace itself (``dvc exp run``), which keeps the
experiment's outputs there and leaves ``params.yaml`` holding its parameters (the
overrides are always made on the baseline commit's ``params.yaml``). Afterwards, and
with ``--export`` alone, the experiments' results are read (``dvc.api.read`` at their
commits) into ``eval/benchmark/`` (tracked): per seed the test and validation reports
and its runs (``runs.csv``), and ``summary.json`` / ``summary.md`` with the quality
figures per seed and their mean and spread over seeds; the seeds of an earlier summary
are kept (run ``SEEDS=1`` after ``SEEDS=0`` and the summary holds both), from the
tracked record alone when their experiments are not in the clone (``export``).
``--dry`` prints the overrides and checks them (``nbv.common.config.load_params``)
without running anything. The last line printed is one line of JSON.

On a Dask cluster (``cluster.scheduler``, docs/scaling.md) the renders, samples and
exploration runs of the experiment spread over its workers: pass
``--set cluster.scheduler=tcp://host:8786``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from large import check, experiment_commit  # noqa: E402

from nbv.common.config import load_params  # noqa: E402

BIN = os.path.dirname(sys.executable)  # the venv's dvc runs the stages, as in make
os.environ["PATH"] = f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"
os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

TRAIN_EXTRA = {f"room_{100 + k}": {"seed": 100 + k, "shape": "auto"} for k in range(6)}
TEST_PROCEDURAL = {f"room_{200 + k}": {"seed": 200 + k, "shape": "rect" if k % 2 == 0 else "L"}
                   for k in range(12)}
TEST_DEFAULT = ("room_003", "room_004", "room_005")
"""The default held-out procedural rooms, kept among the test rooms."""
VALIDATION_PROCEDURAL = {f"room_{300 + k}": {"seed": 300 + k, "shape": "auto"} for k in range(3)}
TEST_HOUSES = {f"house_{400 + k}": {"seed": 400 + k, "count": 4} for k in range(3)}
VALIDATION_HOUSES = {"house_410": {"seed": 410, "count": 4}}
MESH_HOUSES = {"morse_house": {"path": "tests/data/morse_apartment.ply", "up_axis": "z",
                               "unit_scale": 1.0, "winding": "auto", "centres": "auto",
                               "count": 4}}
"""The MORSE apartment (the default mesh room ``morse``) taken as a house: its rooms."""
ROUNDS = {"r1": "r0", "r2": "r1", "r3": "r2"}
LEARNED = ("CNN5D", "CNN5DVisits", *(f"CNN5D@{r}" for r in ROUNDS))
_COMMON = {
    "train.models": "[CNNDepth,CNN5D,CNN5DVisits]",
    "onpolicy.aggregate": "all",
    "onpolicy.beta": "0.5",
    "onpolicy.model": "CNN5D",
    "explore.strategies": ("[Random,BaseGain,Count,OracleDepth,OracleDepth2,OracleDepth3,"
                           f"CombGain,{','.join(LEARNED)}]"),
    "explore.ours": "null",
    "evaluate.unseen_rooms": "[]",
}
RECIPES = {
    "soft": {**_COMMON, "~onpolicy.train": None, "+onpolicy.train": "{target:soft}"},
    "value": {**_COMMON, "train.target": "value", "train.value_horizon": "10"},
}
"""What the benchmark sets besides the rooms (module docstring): ``soft``, the rounds'
soft targets of the OracleDepth2 gains (``onpolicy.train: {target: soft}``, chosen on the
validation rooms by ``scripts/round_variants.py``; the paper-recipe models keep the hard
label), or ``value``, value targets over 10 moves for every model (the recipe of the
first three-seed run); ``~key``: a deletion (no value)."""
RECIPE_NAMES = {"soft": "benchmark-soft", "value": "benchmark"}
"""The experiments' names by recipe (``value``'s: the first three-seed run's)."""
EXPORT = ("eval/exploration/metrics.json", "eval/exploration/paired.json",
          "eval/exploration/timing.json",
          "eval/exploration/findings.md",
          "eval/exploration/timing.md", "eval/exploration/coverage.png",
          "eval/exploration/final.png", "eval/exploration/validation/metrics.json",
          "eval/exploration/validation/table.md",
          *(f"metrics/train_onpolicy/{r}/metrics.json" for r in ROUNDS),
          *(f"metrics/dataset_onpolicy/{r}.json" for r in ROUNDS),
          *(f"data/onpolicy/{r}/{r}/summary.json" for r in ROUNDS))
"""The files of each experiment copied into ``--out/seed_<k>/`` (same relative paths)."""
RUNS_CSV = "runs.csv"
"""Each exported seed's runs (``runs_of_coverage``: strategy, room, start, final coverage,
AUC) in ``--out/seed_<k>/``: the pairing over seeds is rebuilt from git alone when the
experiment itself (its commit, its DVC outputs) is gone."""
RUNS_COLUMNS = ("strategy", "room", "start", "final", "auc")


def _dict(d: dict) -> str:
    """A mapping as one Hydra override value: ``{seed:200,shape:rect}``."""
    return "{" + ",".join(f"{k}:{v}" for k, v in d.items()) + "}"


def house_rooms(raw: dict, houses: dict, procedural: bool) -> list[str]:
    """The rooms (``<house>_<k>``) of ``houses`` as the houses stages will propose them:
    the stages' own functions on ``raw`` (the baseline's params.yaml as a mapping) with the
    houses added (``--set`` overrides of the scenes or the sphere are not seen here)."""
    from nbv.common.config_data import DataParams, from_dict
    from nbv.scenes.houses import build_house
    from nbv.scenes.procedural_houses import build_procedural_house

    raw = json.loads(json.dumps(raw))
    raw["scenes"]["procedural_houses" if procedural else "houses"].update(houses)
    data = from_dict(DataParams, {k: raw[k] for k in raw if k in
                                  ("base", "rooms", "scenes", "render", "samples", "cluster")})
    out = []
    for name in houses:
        house = build_procedural_house(name, data) if procedural else build_house(name, data, ROOT)
        out += list(house.meta["rooms"])
    return out


def room_sets(raw: dict) -> dict[str, list[str]]:
    """{train, validation, test, houses...}: the benchmark's rooms (module docstring)."""
    test_houses = house_rooms(raw, TEST_HOUSES, True)
    val_houses = house_rooms(raw, VALIDATION_HOUSES, True)
    mesh_house = house_rooms(raw, MESH_HOUSES, False)
    return {"train": [*raw["dataset"]["train_rooms"], *TRAIN_EXTRA],
            "validation": [*VALIDATION_PROCEDURAL, *val_houses],
            "test": [*TEST_DEFAULT, *TEST_PROCEDURAL, *test_houses, *mesh_house],
            "house_rooms": [*test_houses, *val_houses, *mesh_house]}


def overrides(raw: dict, sets: dict[str, list[str]], seed: int,
              recipe: str = "soft") -> list[str]:
    """The ``-S`` overrides of training seed ``seed`` under ``RECIPES[recipe]``, in order."""
    new_rooms = [*TRAIN_EXTRA, *TEST_PROCEDURAL, *VALIDATION_PROCEDURAL, *sets["house_rooms"]]
    clash = set(new_rooms) & set(raw["rooms"])
    if clash:
        raise SystemExit(f"error: params.yaml already lists rooms {sorted(clash)}")
    out = [f"rooms=[{','.join([*raw['rooms'], *new_rooms])}]",
           f"dataset.train_rooms=[{','.join(sets['train'])}]",
           f"explore.rooms=[{','.join(sets['test'])}]",
           f"explore.validation_rooms=[{','.join(sets['validation'])}]"]
    for rooms in (TRAIN_EXTRA, TEST_PROCEDURAL, VALIDATION_PROCEDURAL):
        out += [f"+scenes.procedural_rooms.{r}={_dict(v)}" for r, v in rooms.items()]
    out += [f"+scenes.procedural_houses.{h}={_dict(v)}"
            for h, v in {**TEST_HOUSES, **VALIDATION_HOUSES}.items()]
    out += [f"+scenes.houses.{h}={_dict(v)}" for h, v in MESH_HOUSES.items()]
    for r in sets["house_rooms"]:
        house, k = r.rsplit("_", 1)
        out.append(f"+scenes.house_rooms.{r}={{house:{house},centre:{k}}}")
    out += ["~onpolicy.rounds", f"+onpolicy.rounds={_dict(ROUNDS)}"]
    out += [k if v is None else f"{k}={v}" for k, v in RECIPES[recipe].items()]  # ~: delete
    return out + [f"train.seed={seed}"]


def run_seed(name: str, ovr: list[str], temp: bool = True) -> float:
    cmd = ["dvc", "exp", "run", *(["--temp"] if temp else []), "-n", name,
           *(x for o in ovr for x in ("-S", o))]
    print(f"$ dvc exp run {'--temp ' if temp else ''}-n {name} ({len(ovr)} overrides)",
          flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True)
    return time.perf_counter() - t0


# --------------------------------------------------------------------------- #
# Export
# --------------------------------------------------------------------------- #
QUALITY = ("test_rooms", "room_kinds", "validation_rooms", "ours", "ours_chosen_on",
           "ours_final", "ours_auc", "od2_final", "od2_auc", "count_auc", "basegain_final",
           "ours_minus_od2_auc", "ours_minus_od2_auc_se", "ours_minus_count_auc",
           "ours_minus_count_auc_se")
"""The quality keys the summary carries (the explore stage's ``quality`` section; ours'
median decision time, ``ours_median_ms``, is timing.json's: measured, not a function of
the inputs)."""
HANDMADE = ("Random", "BaseGain", "Count", "OracleDepth", "OracleDepth2", "OracleDepth3",
            "CombGain")


def seed_summary(report: dict, paired: dict, validation: dict, train_kinds: set[str],
                 timing: dict | None = None) -> dict:
    """One seed's figures: the quality section, ours paired with every hand-made
    strategy (pooled and per kind), the leave-one-kind-out score (the test kinds no
    training room has) and the validation ranking that chose ours."""
    from nbv.explore.simulate import POOLED

    q = report["quality"]
    ours = q["ours"]
    out = {k: q.get(k) for k in QUALITY}
    out["ours_median_ms"] = (timing or {}).get(ours, {}).get("median_ms")
    out["ours_vs"] = {kind: {b: p for b, p in paired[kind].get(ours, {}).items()}
                      for kind in paired}
    loko = {}
    for kind, entry in report.get("by_kind", {}).items():
        if kind == POOLED or kind in train_kinds:
            continue
        S = entry["strategies"]
        loko[kind] = {"rooms": len(entry["rooms"]),
                      **{f"{who}_{m}": S[name][f"{m}_mean"] if name in S else None
                         for who, name in (("ours", ours), ("basegain", "BaseGain"))
                         for m in ("final", "auc")}}
    out["leave_one_kind_out"] = loko
    out["validation_ranking"] = validation.get("ranking", [])
    out["strategies"] = {n: {"final": s["final_mean"], "auc": s["auc_mean"]}
                         for n, s in report["strategies"].items()}
    return out


def over_seeds(per_seed: dict[str, dict]) -> dict:
    """Mean and standard deviation over seeds of every numeric quality figure."""
    out = {}
    for k in ("ours_final", "ours_auc", "od2_final", "od2_auc", "count_auc",
              "basegain_final", "ours_minus_od2_auc", "ours_minus_count_auc",
              "ours_median_ms"):
        v = [s[k] for s in per_seed.values() if s.get(k) is not None]
        if v:
            out[k] = {"mean": round(float(np.mean(v)), 6),
                      "std": round(float(np.std(v, ddof=1)), 6) if len(v) > 1 else None,
                      "seeds": len(v)}
    return out


def runs_of_coverage(text: str) -> dict[tuple[str, str, int], tuple[float, float]]:
    """(strategy, room, start) -> (final coverage, AUC) of every run in the text of an
    experiment's ``eval/exploration/coverage.csv`` (``nbv.explore.report.coverage_csv``:
    one row a step, in step order; the AUC is the mean coverage over steps 0..steps, as
    ``Episode.auc``, from the six decimals written)."""
    import csv
    import io

    from nbv.explore.report import COVERAGE_COLUMNS

    rows = csv.reader(io.StringIO(text))
    header = tuple(next(rows, ()))
    if header != COVERAGE_COLUMNS:
        raise ValueError(f"coverage.csv: columns {header}, expected {COVERAGE_COLUMNS}")
    cov: dict[tuple[str, str, int], list[float]] = {}
    for strategy, room, start, _step, _view, _move, _fallback, c in rows:
        cov.setdefault((strategy, room, int(start)), []).append(float(c))
    return {k: (v[-1], float(np.mean(v))) for k, v in cov.items()}


def runs_csv(runs: dict[tuple[str, str, int], tuple[float, float]]) -> str:
    """``RUNS_CSV``'s text of ``runs_of_coverage``'s runs (sorted; the figures exact)."""
    lines = [",".join(RUNS_COLUMNS)]
    lines += [f"{s},{room},{start},{f!r},{a!r}" for (s, room, start), (f, a) in sorted(runs.items())]
    return "\n".join(lines) + "\n"


def read_runs_csv(text: str, where: str) -> dict[tuple[str, str, int], tuple[float, float]]:
    """``runs_csv``'s text back into runs (``where``: the file, for the error)."""
    import csv
    import io

    rows = csv.reader(io.StringIO(text))
    header = tuple(next(rows, ()))
    if header != RUNS_COLUMNS:
        raise ValueError(f"{where}: columns {header}, expected {RUNS_COLUMNS}")
    return {(s, room, int(start)): (float(f), float(a)) for s, room, start, f, a in rows}


def _fold_aggregates(e: dict, diff: dict, rooms: list[str], per_seed: dict,
                     known: list[tuple[int, frozenset]], aggregates: list[dict]) -> None:
    """Fold seeds known only by their own paired figures (``aggregates``: entries of
    ``seed_summary``'s ``ours_vs``: runs, rooms, mean, per-run SE and room-clustered SE)
    into ``e``, the pairing of the seeds whose runs are known (``diff``: their
    differences, ``rooms``: each difference's room; ``known``: each such seed's run
    count and (room, start) keys). Every seed must run
    the same (room, start) set (checked on the counts and the known seeds' rooms): then
    the combined cluster-robust residual of a room is the sum of the seeds' own (the
    seeds' mean shifts cancel within a room), so the combined room-clustered SE is at
    most the run-weighted mean of the parts' (``se_rooms_bound``), and the mean and the
    per-run SE are those of all the runs (to the six decimals the figures are kept to)."""
    from nbv.explore.simulate import clustered_standard_error, standard_error

    counts = {k for k, _ in known} | {a["runs"] for a in aggregates}
    n_rooms = ({len({room for room, _ in r}) for _, r in known}
               | {a["rooms"] for a in aggregates})
    if len(counts) > 1 or len(n_rooms) > 1 or len({r for _, r in known}) > 1:
        raise ValueError("seeds with different runs (rooms or starts) cannot be paired over "
                         f"seeds: runs per seed {sorted(counts)}, rooms {sorted(n_rooms)}")
    parts = []  # (runs, {metric: (mean, per-run se, clustered se)})
    if known:
        parts.append((e["runs"], {m: (float(np.mean(diff[m])), standard_error(diff[m]),
                                      clustered_standard_error(diff[m], rooms))
                                  for m in ("final", "auc")}))
    for a in aggregates:
        parts.append((a["runs"], {m: (a[f"{m}_mean"], a[f"{m}_se"], a[f"{m}_se_rooms"])
                                  for m in ("final", "auc")}))
        for m in ("final", "auc"):
            per_seed[m].append(a[f"{m}_mean"])
    n = sum(k for k, _ in parts)
    e.update(runs=n, rooms=n_rooms.pop(), seeds=len(per_seed["final"]), se_rooms_bound=True)
    for m in ("final", "auc"):
        mean = sum(k * f[m][0] for k, f in parts) / n
        # the per-run SE: the parts' sums of squares about the combined mean (a part of
        # one run has no SE and no spread of its own)
        ss = sum((k - 1) * k * (f[m][1] or 0.0) ** 2 + k * (f[m][0] - mean) ** 2
                 for k, f in parts)
        se_rooms = [f[m][2] for _, f in parts]
        e[f"{m}_mean"] = round(mean, 6)
        e[f"{m}_se"] = round(float(np.sqrt(ss / (n - 1) / n)), 6) if n > 1 else None
        e[f"{m}_se_rooms"] = (None if None in se_rooms else
                              round(sum(k * s for (k, _), s in zip(parts, se_rooms)) / n, 6))


def paired_over_seeds(runs: dict[str, dict], ours: dict[str, str], kinds: dict[str, str],
                      against=HANDMADE, aggregates: dict[str, dict] | None = None
                      ) -> dict[str, dict[str, dict]]:
    """Ours (each seed's own, chosen on validation) minus each strategy of ``against``,
    paired over the same (seed, room, start) runs of every seed, per kind and pooled:
    the mean, the per-run SE and the SE clustered by room (a room's runs of every seed
    one cluster: ``nbv.explore.simulate.clustered_standard_error``), and the spread over
    seeds of the per-seed means (``seed_std``: what a room-clustered SE does not see, a
    shift every room shares). ``runs``: seed -> ``runs_of_coverage``; ``kinds``: room ->
    kind. ``aggregates``: seed -> that seed's own paired figures (``seed_summary``'s
    ``ours_vs``) for a seed whose runs are gone: folded in by ``_fold_aggregates``, the
    clustered SE then an upper bound (``se_rooms_bound``)."""
    from nbv.explore.simulate import POOLED, clustered_standard_error, standard_error

    aggregates = aggregates or {}
    out: dict[str, dict[str, dict]] = {}
    known_kinds = set(kinds.values()) | ({k for a in aggregates.values() for k in a} - {POOLED})
    for kind in [*sorted(known_kinds), POOLED]:
        out[kind] = {}
        for b in against:
            diff = {"final": [], "auc": []}
            rooms, per_seed, known = [], {"final": [], "auc": []}, []
            for seed, r in runs.items():
                keys = [(room, start) for (s, room, start) in r
                        if s == ours[seed] and (kind == POOLED or kinds.get(room) == kind)
                        and (b, room, start) in r]
                if not keys:
                    continue
                for i, m in enumerate(("final", "auc")):
                    d = [r[(ours[seed], *k)][i] - r[(b, *k)][i] for k in keys]
                    diff[m] += d
                    per_seed[m].append(float(np.mean(d)))
                rooms += [k[0] for k in keys]
                known.append((len(keys), frozenset(keys)))
            parts = {k: a[kind][b] for k, a in aggregates.items() if b in a.get(kind, {})}
            if not rooms and not parts:
                continue
            e = {"runs": len(rooms), "rooms": len(set(rooms)), "seeds": len(per_seed["final"])}
            if aggregates:
                if len(known) != len(runs) or len(parts) != len(aggregates):
                    lacking = sorted(set(aggregates) - set(parts)) or "a seed with runs"
                    raise ValueError(f"{kind}/{b}: not every seed has this pairing "
                                     f"(missing in {lacking})")
                _fold_aggregates(e, diff, rooms, per_seed, known, list(parts.values()))
            else:
                for m in ("final", "auc"):
                    e[f"{m}_mean"] = round(float(np.mean(diff[m])), 6)
                    se = standard_error(diff[m])
                    se_rooms = clustered_standard_error(diff[m], rooms)
                    e[f"{m}_se"] = None if se is None else round(se, 6)
                    e[f"{m}_se_rooms"] = None if se_rooms is None else round(se_rooms, 6)
            for m in ("final", "auc"):
                e[f"{m}_seed_std"] = (round(float(np.std(per_seed[m], ddof=1)), 6)
                                      if len(per_seed[m]) > 1 else None)
            out[kind][b] = e
    return out


def targets(paired: dict[str, dict[str, dict]], train_kinds: set[str]) -> dict[str, dict]:
    """The issue's targets judged on ``paired_over_seeds``: a difference is "above" when
    it exceeds 2 room-clustered SE (``met``); the OracleDepth2 target is "at least" (the
    mean >= 0; ``beyond_2se`` the moonshot), per kind and pooled; leave one kind out:
    above BaseGain by 2 SE on final and AUC in every test kind no training room has."""
    from nbv.explore.simulate import POOLED

    def judge(e, m, at_least=False):
        mean, se = e[f"{m}_mean"], e[f"{m}_se_rooms"]
        beyond = se is not None and mean > 2 * se
        return {"mean": mean, "se_rooms": se, "met": bool(mean >= 0 if at_least else beyond),
                "beyond_2se": bool(beyond), "se_rooms_bound": bool(e.get("se_rooms_bound"))}

    pooled = paired[POOLED]
    out = {"final_above_basegain": judge(pooled["BaseGain"], "final"),
           "auc_above_combgain": judge(pooled["CombGain"], "auc"),
           "auc_above_count": judge(pooled["Count"], "auc"),
           "auc_at_least_od2": {k: judge(v["OracleDepth2"], "auc", at_least=True)
                                for k, v in paired.items()},
           "leave_one_kind_out_above_basegain": {
               k: {m: judge(v["BaseGain"], m) for m in ("final", "auc")}
               for k, v in paired.items() if k != POOLED and k not in train_kinds}}
    return out


def strategies_over_seeds(per_seed: dict[str, dict]) -> dict[str, dict]:
    """Each strategy's mean final coverage and AUC over seeds (mean and std of the seeds'
    means; a strategy without a trained model is the same runs in every seed, CombGain
    is not: it ranks by the seed's CNNDepth as well)."""
    names = [n for s in per_seed.values() for n in s["strategies"]]
    out = {}
    for n in dict.fromkeys(names):
        e = {"seeds": sum(n in s["strategies"] for s in per_seed.values())}
        for m in ("final", "auc"):
            v = [s["strategies"][n][m] for s in per_seed.values() if n in s["strategies"]]
            e[m] = round(float(np.mean(v)), 6)
            e[f"{m}_std"] = round(float(np.std(v, ddof=1)), 6) if len(v) > 1 else None
        out[n] = e
    return out


def _f(x, d=3) -> str:
    return "-" if x is None else f"{x:.{d}f}"


def summary_markdown(sm: dict) -> str:
    bases = sorted({s.get("baseline", sm["baseline"])[:7] for s in sm["per_seed"].values()})
    lines = [f"# The benchmark (`{sm['name']}`, baseline {', '.join(bases)})", "",
             f"Seeds: {', '.join(sm['per_seed'])}. Wall time per seed: "
             + ", ".join(f"{k}: {_f(w / 60 if w else None, 1)} min"
                         for k, w in sm["wall_s"].items()) + ".", ""]
    for seed, s in sm["per_seed"].items():
        kinds = ", ".join(f"{k}: {n}" for k, n in s["room_kinds"].items())
        lines += [f"## Seed {seed}", "",
                  f"{s['test_rooms']} test rooms ({kinds}), "
                  f"{s['validation_rooms']} validation rooms. Ours: **{s['ours']}**, chosen on "
                  f"{s['ours_chosen_on']} (median decision {_f(s['ours_median_ms'], 2)} ms).", "",
                  "| | final | AUC |", "|---|---|---|"]
        for n, e in s["strategies"].items():
            lines.append(f"| {n} | {_f(e['final'])} | {_f(e['auc'])} |")
        lines += ["", "Ours minus each hand-made strategy (paired over the same rooms and "
                  "starts; SE clustered by room), per kind and pooled:", "",
                  "| kind | vs | final | SE | AUC | SE |", "|---|---|---|---|---|---|"]
        for kind, vs in s["ours_vs"].items():
            for b, p in vs.items():
                lines.append(f"| {kind} | {b} | {_f(p['final_mean'])} | {_f(p['final_se_rooms'])} "
                             f"| {_f(p['auc_mean'])} | {_f(p['auc_se_rooms'])} |")
        if s["leave_one_kind_out"]:
            lines += ["", "Kinds no training room has (leave one kind out):", "",
                      "| kind | rooms | ours final | BaseGain final | ours AUC | BaseGain AUC |",
                      "|---|---|---|---|---|---|"]
            for kind, e in s["leave_one_kind_out"].items():
                lines.append(f"| {kind} | {e['rooms']} | {_f(e['ours_final'])} | "
                             f"{_f(e['basegain_final'])} | {_f(e['ours_auc'])} | "
                             f"{_f(e['basegain_auc'])} |")
        lines += ["", "Validation ranking (mean AUC) that chose ours:", ""]
        lines += [f"{i + 1}. {r['model']}: AUC {_f(r['auc_mean'])}, final {_f(r['final_mean'])}"
                  for i, r in enumerate(s["validation_ranking"])]
        lines.append("")
    if len(sm["per_seed"]) > 1:
        lines += ["## Over seeds", "", "Each seed's quality figures: mean and standard "
                  "deviation over seeds.", "",
                  "| figure | mean | std | seeds |", "|---|---|---|---|"]
        lines += [f"| {k} | {_f(v['mean'])} | {_f(v['std'])} | {v['seeds']} |"
                  for k, v in sm["over_seeds"].items()]
        lines += ["", "Every strategy over seeds (mean ± std of the seeds' means):", "",
                  "| | final | AUC |", "|---|---|---|"]
        lines += [f"| {n} | {_f(e['final'])} ± {_f(e['final_std'])} | {_f(e['auc'])} ± "
                  f"{_f(e['auc_std'])} |" for n, e in sm["strategies_over_seeds"].items()]
    if sm.get("paired_over_seeds"):
        ours = ", ".join(f"seed {k}: {s['ours']}" for k, s in sm["per_seed"].items())
        lines += ["", "## Paired over seeds", "",
                  f"Ours ({ours}) minus each hand-made strategy over the runs of every seed "
                  "(the same rooms and starts), SE clustered by room (a room's runs of every "
                  "seed one cluster); seed std: the spread of the per-seed means."]
        missing = sm.get("runs_missing") or []
        if missing:
            lines[-1] += (
                f" The runs of seed(s) {', '.join(missing)} are not in this record (no "
                "runs.csv; the experiment's outputs are gone): each enters by its own paired "
                "figures, so the means and per-run SEs are those of all the runs and a "
                "clustered SE marked ≤ is an upper bound (the run-weighted mean of the parts' "
                "clustered SEs: every seed runs the same rooms and starts, so a room's "
                "residuals over seeds add up).")
        lines += ["", "| kind | vs | runs | final | SE | seed std | AUC | SE | seed std |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for kind, vs in sm["paired_over_seeds"].items():
            for b, e in vs.items():
                le = {m: "≤ " if e.get("se_rooms_bound") and e[f"{m}_se_rooms"] is not None
                      else "" for m in ("final", "auc")}
                lines.append(f"| {kind} | {b} | {e['runs']} | {_f(e['final_mean'])} | "
                             f"{le['final']}{_f(e['final_se_rooms'])} | "
                             f"{_f(e['final_seed_std'])} | {_f(e['auc_mean'])} | "
                             f"{le['auc']}{_f(e['auc_se_rooms'])} | "
                             f"{_f(e['auc_seed_std'])} |")
        t = sm["targets"]

        def line(what, j):
            sep = "; SE ≤" if j.get("se_rooms_bound") and j["se_rooms"] is not None else " ±"
            return (f"- {what}: **{'met' if j['met'] else 'missed'}** "
                    f"({j['mean']:+.3f}{sep} {_f(j['se_rooms'])})")
        lines += ["", "Targets (above: by more than 2 room-clustered SE):", "",
                  line("final coverage above BaseGain's", t["final_above_basegain"]),
                  line("AUC above CombGain's", t["auc_above_combgain"]),
                  line("AUC above Count's", t["auc_above_count"])]
        lines += [line(f"AUC at least OracleDepth2's, {k}", j)
                  + (" (beyond 2 SE)" if j["beyond_2se"] else "")
                  for k, j in t["auc_at_least_od2"].items()]
        lines += [line(f"leave one kind out, {k}, {m} above BaseGain's", j)
                  for k, v in t["leave_one_kind_out_above_basegain"].items()
                  for m, j in v.items()]
    return "\n".join(lines) + "\n"


def _in_git(commit: str) -> bool:
    return subprocess.run(["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=ROOT,
                          capture_output=True).returncode == 0


def train_kinds_of(entry: dict) -> set[str]:
    """The room kinds a seed trained on: its ``train_kinds``, or (a summary written before
    they were recorded) its test kinds less the ones it left out."""
    if "train_kinds" in entry:
        return set(entry["train_kinds"])
    return set(entry["room_kinds"]) - set(entry["leave_one_kind_out"])


def export(name: str, seeds: list[int], baseline: str, out_dir: Path,
           wall_s: dict[str, float | None], known: dict[str, str] | None = None,
           recipe: str | None = None, earlier: dict | None = None) -> dict:
    """Each seed's files into ``out_dir/seed_<k>/`` (with ``RUNS_CSV``) and the summary;
    ``known``: the experiment commits of seeds an earlier summary holds (exported again
    from there). A seed whose experiment commit is not in this clone (an earlier
    summary's, from another clone whose DVC cache is gone) keeps its entry of the earlier
    summary (``earlier``) and its tracked ``seed_<k>/``: its runs are read from its
    ``RUNS_CSV``, or, without one, it enters the pairing over seeds by its own paired
    figures (``paired_over_seeds``' ``aggregates``: the clustered SE an upper bound)."""
    import dvc.api

    from nbv.explore.simulate import POOLED

    per_seed, runs, aggregates, kinds, train_kinds = {}, {}, {}, {}, set()
    for seed in seeds:
        commit = (known or {}).get(str(seed)) or experiment_commit(f"{name}-s{seed}", baseline)
        folder = out_dir / f"seed_{seed}"
        if not _in_git(commit):
            entry = (earlier or {}).get("per_seed", {}).get(str(seed))
            if entry is None:
                raise SystemExit(f"error: seed {seed}: experiment commit {commit[:7]} is not in "
                                 f"this clone and {out_dir / 'summary.json'} has no entry for it")
            per_seed[str(seed)] = entry
            train_kinds |= train_kinds_of(entry)
            if not (folder / "eval/exploration/metrics.json").is_file():
                raise SystemExit(f"error: seed {seed}: experiment commit {commit[:7]} is not in "
                                 f"this clone and {folder} lacks its exported report")
            report = json.loads((folder / "eval/exploration/metrics.json").read_text())
            if (folder / RUNS_CSV).is_file():
                runs[str(seed)] = read_runs_csv((folder / RUNS_CSV).read_text(), str(folder / RUNS_CSV))
                how = f"its runs from {folder / RUNS_CSV}"
            else:
                aggregates[str(seed)] = entry["ours_vs"]
                how = "its own paired figures (no runs: the clustered SE over seeds is a bound)"
            print(f"seed {seed}: experiment commit {commit[:7]} is not in this clone: its "
                  f"figures are {out_dir / 'summary.json'}'s, {how}", flush=True)
        else:
            files = {}
            for f in EXPORT:
                files[f] = dvc.api.read(f, repo=str(ROOT), rev=commit, mode="rb")
                path = folder / f
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(files[f])
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "params.yaml"
                path.write_text(dvc.api.read("params.yaml", repo=str(ROOT), rev=commit))
                params = load_params(path)
            seed_kinds = {params.explore.room_kind(r, params.scenes)
                          for r in params.dataset.train_rooms}
            train_kinds |= seed_kinds
            report = json.loads(files["eval/exploration/metrics.json"])
            parent = subprocess.run(["git", "rev-parse", f"{commit}^"], cwd=ROOT, check=True,
                                    capture_output=True, text=True).stdout.strip()
            per_seed[str(seed)] = {
                "experiment_commit": commit, "baseline": parent,
                "train_kinds": sorted(seed_kinds), **seed_summary(
                    report, json.loads(files["eval/exploration/paired.json"])["paired"],
                    json.loads(files["eval/exploration/validation/metrics.json"]), seed_kinds,
                    json.loads(files["eval/exploration/timing.json"]))}
            runs[str(seed)] = runs_of_coverage(dvc.api.read(
                "eval/exploration/coverage.csv", repo=str(ROOT), rev=commit))
            (folder / RUNS_CSV).write_text(runs_csv(runs[str(seed)]))
        kinds.update({room: kind for kind, e in report["by_kind"].items() if kind != POOLED
                      for room in e["rooms"]})
    paired = paired_over_seeds(runs, {k: s["ours"] for k, s in per_seed.items()}, kinds,
                               aggregates=aggregates)
    sm = {"name": name, **({"recipe": recipe} if recipe else {}), "baseline": baseline,
          "wall_s": wall_s, "seeds": len(per_seed),
          "per_seed": per_seed, "over_seeds": over_seeds(per_seed),
          "strategies_over_seeds": strategies_over_seeds(per_seed),
          "paired_over_seeds": paired, "runs_missing": sorted(aggregates, key=int),
          "targets": targets(paired, train_kinds)}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "summary.json").write_text(json.dumps(sm, indent=2) + "\n")
    (out_dir / "summary.md").write_text(summary_markdown(sm))
    print((out_dir / "summary.md").read_text())
    return sm


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds (train.seed)")
    p.add_argument("--recipe", choices=list(RECIPES), default="soft",
                   help="the rounds' recipe (RECIPES; default: the one chosen on validation)")
    p.add_argument("--name", default=None,
                   help="experiments are <name>-s<seed> (default: RECIPE_NAMES[recipe])")
    p.add_argument("--workspace", action="store_true",
                   help="dvc exp run in the workspace itself (default: --temp)")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                   help="more -S overrides, applied last")
    p.add_argument("--dry", action="store_true", help="print and check; run nothing")
    p.add_argument("--out", type=Path, default=None,
                   help="default: eval/benchmark/<recipe>")
    p.add_argument("--export", action="store_true",
                   help="only write the results of experiments already run")
    p.add_argument("--baseline", default="HEAD", help="--export: the commit they ran from")
    args = p.parse_args(argv)
    args.name = args.name or RECIPE_NAMES[args.recipe]
    args.out = args.out or ROOT / "eval" / "benchmark" / args.recipe
    baseline = subprocess.run(["git", "rev-parse", args.baseline], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout.strip()
    raw = yaml.safe_load(subprocess.run(["git", "show", f"{baseline}:params.yaml"], cwd=ROOT,
                                        check=True, capture_output=True, text=True).stdout)
    previous = args.out / "summary.json"
    earlier = json.loads(previous.read_text()) if previous.is_file() else {}
    wall: dict[str, float | None] = dict(earlier.get("wall_s", {}))
    seeds = sorted({*args.seeds, *(int(k) for k in earlier.get("per_seed", {}))})
    if not args.export:
        sets = room_sets(raw)
        print(f"benchmark rooms: {len(sets['train'])} training, {len(sets['validation'])} "
              f"validation, {len(sets['test'])} test", flush=True)
        for seed in args.seeds:
            ovr = overrides(raw, sets, seed, args.recipe) + list(args.set)
            check(ovr)
            if args.dry:
                print("\n".join(ovr))
                continue
            wall[str(seed)] = run_seed(f"{args.name}-s{seed}", ovr, not args.workspace)
        if args.dry:
            print(json.dumps({"name": args.name, "seeds": args.seeds, "dry": True,
                              "rooms": {k: len(v) for k, v in sets.items()}}))
            return
    known = {k: v["experiment_commit"] for k, v in earlier.get("per_seed", {}).items()
             if int(k) not in args.seeds or args.export}
    sm = export(args.name, seeds, baseline, args.out, wall, known, args.recipe, earlier)
    print(json.dumps({"name": args.name, "seeds": seeds, "wall_s": sm["wall_s"],
                      "ours": {k: s["ours"] for k, s in sm["per_seed"].items()}}))


if __name__ == "__main__":
    main()
