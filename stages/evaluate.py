"""DVC stage ``evaluate``: every model of ``train.models`` on the test split and on the
unseen rooms' samples -> ``metrics.json``, ``confusion/<model>[_unseen].png`` and
``table.md`` (ours beside the paper's Table 1) in the output folder.

The unseen rooms (``evaluate.unseen_rooms``, null = ``explore.rooms``) never entered
the dataset; their samples are read from ``--samples`` and balanced like a split."""

from __future__ import annotations

import json
from pathlib import Path

from nbv.common import design
from nbv.common.config import ConfigError, load_params
from nbv.common.io import atomic_dir, write_json
from nbv.history.samplefile import SamplesError
from nbv.learn.checkpoint import CheckpointError, ModelSkipped, check_settings, load_trained
from nbv.learn.dataset import MANIFEST_FILE, DatasetError
from nbv.learn.evaluate import UnseenSamples, confusion_png, evaluate_model, markdown_table
from nbv.learn.inputs import open_split
from nbv.learn.predict import model_seed, resolve_device
from nbv.learn.resnet import MissingWeights
from stages._common import exit_on, stage_args


def _protocol(dataset: str) -> dict:
    """What the test split's figures follow: the dataset manifest's split unit and the
    (room, view) units and rooms its splits share."""
    path = Path(dataset) / MANIFEST_FILE
    try:
        m = json.loads(path.read_text())
        return {"split_by": m["split_by"], "split_unit": m["split_unit"], **m["shared"]}
    except (OSError, ValueError, KeyError) as exc:
        raise DatasetError(f"{path}: no readable dataset manifest with split_by, split_unit "
                           f"and shared ({type(exc).__name__}: {exc}); rerun the dataset "
                           "stage") from None


def _notes(protocol: dict, unseen: UnseenSamples | None, rooms) -> list[str]:
    p = protocol
    lines = [f"Test columns: the dataset's test split, `dataset.split_by: {p['split_by']}` "
             f"(no {p['split_unit']} in two splits"
             + (f"; train and test share {p['views_train_test']} (room, view) units, train "
                f"and val {p['views_train_val']}: the test figures include memorised views"
                if p["split_by"] == "sample" else "") + "). "
             f"The best epoch is chosen on the val split, which shares {p['views_train_val']} "
             f"(room, view) units and {p['rooms_train_val']} rooms with train."]
    if unseen is not None:
        c = unseen.class_counts().tolist()
        lines.append(f"Unseen-room columns: every sample of {', '.join(rooms)} (never in the "
                     f"dataset, nor in training or model selection) without all-zero ones, "
                     f"balanced to the rarest class: {len(unseen)} samples ({c[0]} per class).")
    else:
        lines.append("Unseen-room columns: none (`evaluate.unseen_rooms` is empty).")
    lines.append("Paper rows: the paper's Table 1 (33 rooms, split by sample: views shared "
                 "across splits).")
    return lines


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_params,
                              models_dir="folder of the trained models",
                              dataset="dataset folder with test/ shards",
                              samples="folder of the per-room samples folders",
                              out="output folder of the evaluation")
    tcfg, cfg, seed = params.train, params.evaluate, params.base.seed
    rooms = params.unseen_rooms
    settings = design.data_settings(params.samples)
    k = settings["lookahead"]
    truth = "OracleDepth" if k == 1 else f"OracleDepth{k}"  # the labels' strategy
    import torch

    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    results, unseen_results, notes = {}, {}, []
    with exit_on(CheckpointError, MissingWeights, ConfigError, DatasetError, SamplesError,
                 ValueError, OSError):
        protocol = _protocol(args.dataset)
        caps = [c for c in (params.dataset.cap_per_class, cfg.unseen_per_class) if c]
        unseen = (UnseenSamples(args.samples, rooms, params.dataset.train_rooms, seed,
                                min(caps) if caps else None, settings, tcfg.partition)
                  if rooms else None)
        device = resolve_device(cfg.device, "evaluate.device")
        for model in tcfg.models:
            try:
                ckpt = load_trained(Path(args.models_dir) / model, model)
            except ModelSkipped as exc:
                results[model] = {"skipped": True, "reason": str(exc)}
                print(f"{model}: {exc}")
                continue
            check_settings(ckpt, settings, tcfg.partition)
            data = open_split(args.dataset, "test", model, params.base.depth_max_m, settings,
                              tcfg.partition)
            mseed = model_seed(seed, model)
            r = evaluate_model(ckpt, data, cfg.batch_size, device, tcfg.mlp_weights_path,
                               cfg.max_test_samples, mseed, progress=True)
            results[model] = r
            line = (f"{model}: test accuracy {r['accuracy']:.3f}, avg F1 {r['f1']:.3f} "
                    f"({r['n_test']} samples)")
            if unseen is not None:
                u = evaluate_model(ckpt, unseen.for_model(model, params.base.depth_max_m),
                                   cfg.batch_size, device, tcfg.mlp_weights_path,
                                   cfg.max_test_samples, mseed, progress=True)
                unseen_results[model] = u
                line += f"; unseen rooms avg F1 {u['f1']:.3f} ({u['n_test']} samples)"
            tc = ckpt.train_config
            notes.append(f"{model}: epoch {ckpt.epoch} of {tc.get('epochs')}, "
                         f"{ckpt.metrics.get('val_acc', float('nan')):.3f} validation accuracy")
            print(line)
    strip = lambda r: {k: v for k, v in r.items() if k != "model"}  # noqa: E731
    with atomic_dir(args.out) as tmp:
        metrics = {"protocol": protocol,
                   "test": {m: ({"skipped": True} if r.get("skipped") else strip(r))
                            for m, r in results.items()}}
        if unseen is not None:
            metrics["unseen"] = {"rooms": ",".join(rooms), "n_samples": len(unseen),
                                 "models": {m: strip(r) for m, r in unseen_results.items()}}
        write_json(tmp / "metrics.json", metrics)
        for m, r in results.items():
            if not r.get("skipped"):
                confusion_png(r["confusion"], tmp / "confusion" / f"{m}.png",
                              f"{m}: test accuracy {r['accuracy']:.3f} (n = {r['n_test']})",
                              truth)
        for m, r in unseen_results.items():
            confusion_png(r["confusion"], tmp / "confusion" / f"{m}_unseen.png",
                          f"{m}: unseen rooms accuracy {r['accuracy']:.3f} (n = {r['n_test']})",
                          truth)
        text = ["# Direction classification (the paper's Table 1)", "",
                "Ours: the `dataset`, `train` and `evaluate` sections of params.yaml; the "
                "paper: 33 rooms, 100k samples per class, up to 200 epochs. Chance is 0.25.",
                "", *[f"- {n}" for n in _notes(protocol, unseen, rooms)], "",
                markdown_table(results, unseen_results if unseen is not None else None),
                *[f"- {n}" for n in notes]]
        (tmp / "table.md").write_text("\n".join(text).rstrip() + "\n")
    print(f"{len(results)} models -> {args.out}")


if __name__ == "__main__":
    main()
