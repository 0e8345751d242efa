"""DVC stage ``dataset_onpolicy@<round>``: the training rooms' neighbourhood samples
mixed with a round's on-policy aggregate (``onpolicy.share`` of every class in every
split; balance and split rules as the ``dataset`` stage's, docs/dataset-schema.md)
-> ``<out>/{train,val,test}/shard_NNNNN.h5`` with the on-policy arrays, the manifest
in ``<out>`` and at ``--manifest``."""

from __future__ import annotations

import time

from nbv.common import design
from nbv.common.config import ConfigError, load_params
from nbv.common.io import atomic_dir, write_json
from nbv.history.samplefile import SamplesError
from nbv.learn.dataset import DatasetError
from nbv.learn.mix import build_mixed_dataset
from nbv.learn.shards import SPLITS
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_params,
                              samples="folder of the per-room samples folders",
                              onpolicy="the round's on-policy aggregate folder",
                              out="output folder of the mixed dataset",
                              manifest="manifest JSON (DVC metrics)")
    cfg, base = params.dataset, params.base
    held_out = (*params.explore.rooms, *params.unseen_rooms)
    t0 = time.perf_counter()
    with exit_on(ConfigError, DatasetError, SamplesError):
        with atomic_dir(args.out) as tmp:
            manifest = build_mixed_dataset(args.samples, args.onpolicy, tmp, cfg,
                                           params.onpolicy.share, base.seed, base.depth_max_m,
                                           exclude_rooms=held_out, progress=True,
                                           expect=design.data_settings(params.samples),
                                           aggregate=params.onpolicy.aggregate,
                                           all_zero=("by_value"
                                                     if params.round_train.target == "value"
                                                     else "drop"))
    write_json(args.manifest, manifest)
    for s in SPLITS:
        c = manifest["onpolicy"]["counts"][s]
        print(f"{s:5s}: {manifest['counts'][s]['total']:7d} samples, {c['onpolicy']} on-policy "
              f"(share {c['share']:.3f}), {len(manifest['shards'][s])} shard(s)")
    print(f"dataset_onpolicy: {manifest['n_samples']} samples in {time.perf_counter() - t0:.1f} s "
          f"-> {args.out}")


if __name__ == "__main__":
    main()
