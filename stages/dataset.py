"""DVC stage ``dataset``: the training rooms' samples -> balanced, split HDF5 shards.

Writes ``<out>/{train,val,test}/shard_NNNNN.h5`` and ``<out>/manifest.json``
(atomically, as one folder), and the same manifest at ``--manifest`` for
``dvc metrics show``. Schema and method: ``docs/dataset-schema.md``.
"""

from __future__ import annotations

import time

from nbv.common import design
from nbv.common.config import ConfigError, load_params
from nbv.common.io import atomic_dir, write_json
from nbv.common.names import DIRECTIONS
from nbv.history.samplefile import SamplesError
from nbv.learn.dataset import DatasetError, build_dataset
from nbv.learn.shards import SPLITS
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_params,
                              samples="folder of the per-room samples folders",
                              out="output folder of the dataset",
                              manifest="manifest JSON (DVC metrics)")
    cfg, base = params.dataset, params.base
    t0 = time.perf_counter()
    with exit_on(ConfigError, DatasetError, SamplesError):
        with atomic_dir(args.out) as tmp:
            manifest = build_dataset(args.samples, tmp, cfg, base.seed, base.depth_max_m,
                                     exclude_rooms=params.explore.rooms, progress=True,
                                     expect=design.data_settings(params.samples))
    write_json(args.manifest, manifest)
    for s in SPLITS:
        c = manifest["counts"][s]
        per = " ".join(f"{d} {c[d]}" for d in DIRECTIONS)
        print(f"{s:5s}: {c['total']:7d} samples ({per}) in {len(manifest['shards'][s])} "
              f"shard(s), rooms {manifest['rooms'][s] or '-'}")
    print(f"dataset: {manifest['n_samples']} samples in {time.perf_counter() - t0:.1f} s "
          f"-> {args.out}")


if __name__ == "__main__":
    main()
