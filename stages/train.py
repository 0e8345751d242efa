"""DVC stage ``train@<model>``: train one model of the ablation -> ``models/<model>/``.

Writes ``model.pt`` (best epoch by validation accuracy), ``history.csv`` (per-epoch
loss and accuracy) and ``metrics.json``, the last two copied into ``--metrics`` when
given (``metrics/train/<model>/``, tracked in git); an MLP model without ResNet-101 weights
(``train.mlp_weights_path: null``) is skipped: ``skipped.json`` says why, exit 0.
"""

from __future__ import annotations

import sys

from nbv.common import design
from nbv.common.config import load_params
from nbv.common.io import atomic_dir
from nbv.common.names import MLP_MODELS
from nbv.learn.inputs import open_split
from nbv.learn.predict import model_seed
from nbv.learn.resnet import MissingWeights, WeightsError, require_weights
from nbv.learn.train import copy_metrics, train_model, write_skipped
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_params,
                              optional={"metrics": "folder for copies of metrics.json "
                                                   "and history.csv (tracked in git)"},
                              model="model name (one of train.models)",
                              dataset="dataset folder with train/ and val/ shards",
                              out="output folder of the model")
    cfg = params.train
    if args.model not in cfg.models:
        sys.exit(f"error: --model {args.model!r} is not in train.models "
                 f"({', '.join(cfg.models)})")
    if args.model in MLP_MODELS:
        try:
            require_weights(cfg.mlp_weights_path, who=args.model)
        except MissingWeights as exc:
            print(exc)
            with atomic_dir(args.out) as tmp:
                write_skipped(tmp, args.model, str(exc))
            if args.metrics:
                copy_metrics(args.out, args.metrics)
            return
        except WeightsError as exc:
            sys.exit(f"error: {exc}")
    import torch

    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    with exit_on(ValueError, OSError):  # ConfigError, WeightsError, shard errors included
        settings = design.data_settings(params.samples)
        train, val = (open_split(args.dataset, split, args.model, params.base.depth_max_m,
                                 settings, cfg.partition) for split in ("train", "val"))
        with atomic_dir(args.out) as tmp:
            seed = model_seed(params.base.seed, args.model, cfg.seed)
            m = train_model(args.model, train, val, cfg, tmp, seed, data_settings=settings)
        if args.metrics:
            copy_metrics(args.out, args.metrics)
    print(f"{args.model}: best epoch {m['best_epoch']}/{m['epochs']}, val acc {m['val_acc']:.3f} "
          f"({m['n_train']} train / {m['n_val']} val samples, {m['device']}, "
          f"{m['train_samples_per_s']:.0f} samples/s, {m['seconds']:.0f} s) -> {args.out}")


if __name__ == "__main__":
    main()
