"""DVC stage ``evaluate``: every model of ``train.models`` on the test split ->
``metrics.json``, ``confusion/<model>.png`` and ``table.md`` (ours beside the paper's
Table 1) in the output folder."""

from __future__ import annotations

from pathlib import Path

from nbv.checkpoint import CheckpointError, ModelSkipped, load_trained, model_seed, resolve_device
from nbv.evaluate import confusion_png, evaluate_model, markdown_table
from nbv.inputs import open_split
from nbv.io import atomic_dir, write_json
from nbv.resnet import MissingWeights
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv,
                              models_dir="folder of the trained models",
                              dataset="dataset folder with test/ shards",
                              out="output folder of the evaluation")
    tcfg, cfg = params.train, params.evaluate
    import torch

    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    results, notes = {}, []
    with exit_on(CheckpointError, MissingWeights, ValueError, OSError):
        device = resolve_device(cfg.device, "evaluate.device")
        for model in tcfg.models:
            try:
                ckpt = load_trained(Path(args.models_dir) / model, model)
            except ModelSkipped as exc:
                results[model] = {"skipped": True, "reason": str(exc)}
                print(f"{model}: {exc}")
                continue
            data = open_split(args.dataset, "test", model, params.base.depth_max_m)
            r = evaluate_model(ckpt, data, cfg.batch_size, device, tcfg.mlp_weights_path,
                               cfg.max_test_samples, model_seed(params.base.seed, model),
                               progress=True)
            results[model] = r
            tc = ckpt.train_config
            notes.append(f"{model}: epoch {ckpt.epoch} of {tc.get('epochs')}, "
                         f"{ckpt.metrics.get('val_acc', float('nan')):.3f} validation accuracy")
            print(f"{model}: test accuracy {r['accuracy']:.3f}, avg F1 {r['f1']:.3f} "
                  f"({r['n_test']} samples)")
    with atomic_dir(args.out) as tmp:
        metrics = {m: ({"skipped": True} if r.get("skipped") else
                       {k: v for k, v in r.items() if k != "model"}) for m, r in results.items()}
        write_json(tmp / "metrics.json", metrics)
        for m, r in results.items():
            if not r.get("skipped"):
                confusion_png(r["confusion"], tmp / "confusion" / f"{m}.png",
                              f"{m}: test accuracy {r['accuracy']:.3f} (n = {r['n_test']})")
        text = ["# Direction classification on the test split (the paper's Table 1)", "",
                "Ours: the `train` and `evaluate` sections of params.yaml; the paper: "
                "33 rooms, 100k samples per class, up to 200 epochs. Chance is 0.25.", "",
                markdown_table(results), *[f"- {n}" for n in notes]]
        (tmp / "table.md").write_text("\n".join(text).rstrip() + "\n")
    print(f"{len(results)} models -> {args.out}")


if __name__ == "__main__":
    main()
