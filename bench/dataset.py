"""Benchmark of the dataset stage: shard writing, loading, size, training batches.

Builds synthetic per-room samples files of realistic size (34 samples per view, the
count of a view with 6 neighbours; ``--renders`` swaps in real depth from the render
stage's files), runs the dataset stage's library (gather, balance, split, write
shards), loads the train split with the in-memory reader and times training batches
of 256. With ``--compare`` it also measures every compression filter on the train
split (size, write and load speed, sorted vs shuffled sample order).

Ends with one line of JSON:
``{"write_samples_per_s", "load_samples_per_s", "bytes_per_sample", "train_batch_ms"}``.

    python bench/dataset.py [--rooms 3] [--views 100] [--renders data/renders] [--compare]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import h5py  # noqa: E402
import numpy as np  # noqa: E402

from nbv.common.config import load_params  # noqa: E402
from nbv.history.samplefile import SAMPLES_FILE, write_samples  # noqa: E402
from nbv.history.utility import resize_input, scaled_depth_input  # noqa: E402
from nbv.learn.dataset import build_dataset  # noqa: E402
from nbv.learn.inputs import ShardDataset  # noqa: E402
from nbv.learn.shards import SCHEMA, read_shard, write_shard  # noqa: E402
from tests.fixtures_samples import DEFAULT_CAMERA, synthetic_room_arrays  # noqa: E402

MODEL = "CNN5D"  # the widest input (depth + four partitions): the slowest batches
BATCH = 256


def real_depth(renders: Path, room_index: int, n_views: int):
    """(V, 64, 64) depth and scaled depth of the first V views of a rendered room."""
    from nbv.scenes.frames import FRAMES_FILE, read_frames

    rooms = sorted(p for p in renders.iterdir() if (p / FRAMES_FILE).is_file())
    frames = read_frames(rooms[room_index % len(rooms)] / FRAMES_FILE)
    d = frames.depth_m[:n_views]
    return (np.stack([resize_input(x) for x in d]),
            np.stack([scaled_depth_input(x, DEFAULT_CAMERA) for x in d]))


def make_samples(root: Path, n_rooms: int, n_views: int, renders: Path | None) -> int:
    total = 0
    for r in range(n_rooms):
        name = f"bench_{r:02d}"
        a = synthetic_room_arrays(name, n_views=n_views, combos=10, seed=r)
        if renders is not None:
            a["depth"], a["scaled_depth"] = real_depth(renders, r, n_views)
        write_samples(root / name / SAMPLES_FILE, a,
                      {"room": name, "n_views": n_views, "seed": r, "params_hash": "bench",
                       "depth_max_m": 5.5})
        total += len(a["view"])
    return total


def timed(fn, repeat: int = 1, clock=time.perf_counter):
    """(best time of ``repeat`` runs, last result); ``clock`` wall (default) or CPU time."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = clock()
        out = fn()
        best = min(best, clock() - t0)
    return best, out


def compare_filters(train_dir: Path, tmp: Path) -> list[dict]:
    """Every filter on the whole train split as one file: size, write and load speed.

    Speeds use this process's CPU time (h5py filters run in-process, single-threaded),
    so other jobs on a shared machine do not skew the comparison.
    """
    cpu = time.process_time
    parts = [read_shard(p)[0] for p in sorted(train_dir.glob("*.h5"))]
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in SCHEMA}
    n = len(arrays["label"])
    order = np.random.default_rng([0]).permutation(n)
    shuffled = {k: v[order] for k, v in arrays.items()}
    attrs = {k: v for k, v in read_shard(sorted(train_dir.glob("*.h5"))[0], [])[1].items()
             if k not in ("schema", "n_samples", "code_version")}
    rows = []
    for name, comp, level in [("none", "none", 0), ("lzf", "lzf", 0), ("gzip-1", "gzip", 1),
                              ("gzip-4", "gzip", 4), ("gzip-6", "gzip", 6),
                              ("gzip-9", "gzip", 9)]:
        for order_name, data in (("sorted", arrays), ("shuffled", shuffled)):
            path = tmp / f"cmp_{name}_{order_name}.h5"
            tw, _ = timed(lambda: write_shard(path, data, attrs, comp, level),
                          repeat=1 if level >= 6 else 2, clock=cpu)
            tr, _ = timed(lambda: read_shard(path), repeat=3, clock=cpu)
            tm, _ = timed(lambda: ShardDataset(path, MODEL, 5.5), repeat=3, clock=cpu)
            per_key = {}
            with h5py.File(path) as f:
                for k in SCHEMA:
                    per_key[k] = f[k].id.get_storage_size() / n
            rows.append({"filter": name, "order": order_name,
                         "bytes_per_sample": path.stat().st_size / n,
                         "write_samples_per_s": n / tw, "read_all_samples_per_s": n / tr,
                         "load_cnn5d_samples_per_s": n / tm, "per_key": per_key})
            path.unlink()
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rooms", type=int, default=3)
    p.add_argument("--views", type=int, default=100, help="views per room (34 samples each)")
    p.add_argument("--renders", type=Path, help="render-stage folder: use its real depth")
    p.add_argument("--compression", default="gzip", choices=["none", "lzf", "gzip"])
    p.add_argument("--compare", action="store_true", help="measure every filter too")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="nbv-bench-dataset-") as tmp:
        tmp = Path(tmp)
        t_make, n_in = timed(lambda: make_samples(tmp / "samples", args.rooms, args.views,
                                                  args.renders))
        print(f"synthetic samples: {args.rooms} rooms x {args.views} views, {n_in} samples "
              f"({t_make:.1f} s){' with real depth' if args.renders else ''}")
        rooms = tuple(f"bench_{r:02d}" for r in range(args.rooms))
        cfg = dataclasses.replace(load_params(ROOT / "params.yaml").dataset, train_rooms=rooms,
                                  shard_size=4096, compression=args.compression)
        t_write, manifest = timed(lambda: build_dataset(tmp / "samples", tmp / "dataset", cfg,
                                                        2020, 5.5))
        n_out = manifest["n_samples"]
        shards = list((tmp / "dataset").rglob("*.h5"))
        size = sum(s.stat().st_size for s in shards)
        print(f"write: {n_out} balanced samples in {len(shards)} shards, {t_write:.2f} s "
              f"({n_out / t_write:.0f} samples/s, gather + balance + split included), "
              f"{size / n_out:.0f} bytes/sample")
        train = tmp / "dataset" / "train"
        t_load, ds = timed(lambda: ShardDataset(train, MODEL, 5.5), repeat=2)
        print(f"load:  {len(ds)} train samples for {MODEL} in {t_load:.2f} s "
              f"({len(ds) / t_load:.0f} samples/s)")
        rng = np.random.default_rng([0])
        times = []
        for _ in range(40):
            idx = rng.choice(len(ds), size=BATCH, replace=False)
            t0 = time.perf_counter()
            x, y = ds.batch(idx)
            times.append(time.perf_counter() - t0)
        assert x.shape == (BATCH, 5, 64, 64) and y.shape == (BATCH,)
        batch_ms = 1e3 * float(np.median(times))
        import torch

        loader = torch.utils.data.DataLoader(ds, batch_size=BATCH, shuffle=True,
                                             generator=torch.Generator().manual_seed(0))
        t_dl, nb = timed(lambda: sum(1 for _ in loader))
        print(f"batch: {BATCH} samples in {batch_ms:.2f} ms (median of 40, ds.batch); "
              f"DataLoader {1e3 * t_dl / nb:.2f} ms/batch; a CPU training step at "
              f"~300 samples/s takes ~{1e3 * BATCH / 300:.0f} ms")
        if args.compare:
            rows = compare_filters(train, tmp)
            print("\nfilter   order     bytes/sample  write/s   read-all/s  load-CNN5D/s  "
                  "depth  scaled  utility  map   (samples per CPU second; bytes/sample "
                  "per key)")
            for r in rows:
                k = r["per_key"]
                print(f"{r['filter']:8s} {r['order']:9s} {r['bytes_per_sample']:10.0f}  "
                      f"{r['write_samples_per_s']:8.0f}  {r['read_all_samples_per_s']:9.0f}  "
                      f"{r['load_cnn5d_samples_per_s']:11.0f}   {k['depth']:6.0f} "
                      f"{k['scaled_depth']:6.0f} {k['utility']:7.0f} {k['utility_map']:5.0f}")
            print()
    print(json.dumps({"write_samples_per_s": round(n_out / t_write, 1),
                      "load_samples_per_s": round(len(ds) / t_load, 1),
                      "bytes_per_sample": round(size / n_out, 1),
                      "train_batch_ms": round(batch_ms, 3)}))


if __name__ == "__main__":
    main()
