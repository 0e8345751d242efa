"""DVC stage ``train_onpolicy@<round>``: ``onpolicy.model`` trained on the round's mixed
dataset with the ``train`` section's recipe (with ``onpolicy.train``'s overrides) and
the same seed as the paper-recipe model of that name, from a fresh initialisation or
(``onpolicy.warm_start``) from the previous round's ``--previous/<model>``
(``onpolicy.aggregate: all``: every sample, drawn by ``onpolicy.share``'s weights)
-> ``<out>/<model>/`` (model.pt, history.csv, metrics.json): the policy of
the next round, and the on-policy model to compare with ``models/<model>``; metrics.json
and history.csv are copied into ``--metrics`` when given (tracked in git)."""

from __future__ import annotations

import sys
from pathlib import Path

from nbv.common import design
from nbv.common.config import load_params
from nbv.common.io import atomic_dir
from nbv.learn.checkpoint import check_settings, load_trained
from nbv.learn.inputs import open_split
from nbv.learn.mix import split_sampling_weights, split_values
from nbv.learn.predict import model_seed
from nbv.learn.train import copy_metrics, train_model
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_params,
                              optional={"metrics": "folder for copies of metrics.json "
                                                   "and history.csv (tracked in git)"},
                              round="round name (a key of onpolicy.rounds)",
                              dataset="the round's mixed dataset folder (train/, val/)",
                              previous="the previous round's models (onpolicy.warm_start "
                                       "starts from its <model>/)",
                              out="output folder of the round's models")
    model, cfg = params.onpolicy.model, params.round_train
    if args.round not in params.onpolicy.rounds:
        sys.exit(f"error: --round {args.round!r} is not in onpolicy.rounds "
                 f"({', '.join(params.onpolicy.rounds)})")
    import torch

    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    with exit_on(ValueError, OSError):  # ConfigError, shard and checkpoint errors included
        settings = design.data_settings(params.samples)
        train, val = (open_split(args.dataset, split, model, params.base.depth_max_m,
                                 settings, cfg.partition) for split in ("train", "val"))
        weights = None
        if params.onpolicy.aggregate == "all":  # DAgger's aggregate: share weighs, no cap
            weights = tuple(split_sampling_weights(args.dataset, split, params.onpolicy.share)
                            for split in ("train", "val"))
        values = None
        if cfg.target == "value":  # the on-policy states' move values (NaN: none)
            values = tuple(split_values(args.dataset, split) for split in ("train", "val"))
        init = None
        if params.onpolicy.warm_start:  # from the previous round's weights
            init = load_trained(Path(args.previous) / model, model)
            check_settings(init, settings, cfg.partition)
        with atomic_dir(args.out) as tmp:
            seed = model_seed(params.base.seed, model, cfg.seed)
            m = train_model(model, train, val, cfg, tmp / model, seed, data_settings=settings,
                            weights=weights, values=values, init=init)
        if args.metrics:
            copy_metrics(f"{args.out}/{model}", args.metrics)
    print(f"{model} ({args.round}): best epoch {m['best_epoch']}/{m['epochs']}, val acc "
          f"{m['val_acc']:.3f} ({m['n_train']} train / {m['n_val']} val samples, "
          f"{m['train_samples_per_s']:.0f} samples/s, {m['seconds']:.0f} s) -> {args.out}")


if __name__ == "__main__":
    main()
