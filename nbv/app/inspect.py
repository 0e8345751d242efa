"""``nbv inspect SHARD [--png OUT] [--check]``: what a dataset shard holds.

Prints the sample count, class balance, provenance summary (rooms, views, levels,
ties) and the file attributes. ``--png OUT`` writes a montage of random samples
(depth, utility map with an arrow for the label, the four gains). ``--check``
validates the schema and every value (``nbv.learn.shards.check_shard``) and exits 1
naming the first problem. An unreadable shard is an error naming the file (exit 1).

Also runnable as ``python -m nbv.app.inspect``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from nbv.common.io import pyplot, save_png
from nbv.common.names import DIRECTIONS
from nbv.learn.shards import ATTRS, ShardError, check_shard, read_shard

SUMMARY_KEYS = ("label", "room", "view", "level", "n_tied", "gains")
ARROWS = {0: (0, -1), 1: (0, 1), 2: (-1, 0), 3: (1, 0)}  # image (dx, dy): up is -y


def summary(path: Path, arrays: dict, attrs: dict) -> str:
    """The printed report of one shard."""
    n = len(arrays["label"])
    size = path.stat().st_size
    lines = [f"{path}",
             f"  {n} samples, split {attrs.get('split')!r}, shard "
             f"{attrs.get('shard_index')} of {attrs.get('n_shards')} (0-based), "
             f"{size / 1e6:.1f} MB on disk ({size / max(n, 1) / 1e3:.1f} kB/sample)"]
    counts = np.bincount(arrays["label"].astype(np.int64).clip(0, 3), minlength=4)
    lines.append("  classes: " + "  ".join(
        f"{d} {c} ({c / max(n, 1):.1%})" for d, c in zip(DIRECTIONS, counts)))
    rooms = list(attrs.get("rooms") or [])
    rid, rc = np.unique(arrays["room"], return_counts=True)
    lines.append("  rooms:   " + ", ".join(
        f"{rooms[i] if 0 <= i < len(rooms) else f'<bad index {i}>'} {c}"
        for i, c in zip(rid.tolist(), rc.tolist())))
    views = np.unique(arrays["view"])
    if len(views):
        lines.append(f"  views:   {len(views)} distinct of {attrs.get('n_views')} "
                     f"(ids {views.min()}..{views.max()})")
    lv, lc = np.unique(arrays["level"], return_counts=True)
    lines.append("  levels:  " + ", ".join(f"{v:g}: {c}" for v, c in zip(lv, lc)))
    tv, tc = np.unique(arrays["n_tied"], return_counts=True)
    lines.append("  n_tied:  " + ", ".join(f"{v}: {c}" for v, c in zip(tv, tc)))
    if n:
        g = arrays["gains"]
        lines.append("  gains:   median " + "  ".join(
            f"{d} {np.median(g[:, i]):g}" for i, d in enumerate(DIRECTIONS)) + " voxels")
    lines.append("  attributes:")
    width = max(map(len, attrs), default=0)
    for name in [*ATTRS, *(a for a in attrs if a not in ATTRS)]:
        if name in attrs:
            lines.append(f"    {name:{width}s}  {attrs[name]}")
    return "\n".join(lines)


def montage_png(out: str | Path, path: Path, n: int, seed: int) -> Path:
    """A montage of ``n`` random samples: depth over utility map (label arrow, gains)."""
    plt = pyplot()

    light, attrs = read_shard(path, ["label"])
    total = len(light["label"])
    if not total:
        raise ShardError(path, "no samples to draw")
    rng = np.random.default_rng([seed])
    rows = np.sort(rng.choice(total, size=min(n, total), replace=False))
    a, _ = read_shard(path, ["depth", "utility_map", "label", "gains", "room", "view",
                             "level", "combination"], rows=rows)
    rooms = list(attrs.get("rooms") or [])
    depth_max = float(attrs.get("depth_max_m", 5.5))
    k = len(rows)
    fig, axes = plt.subplots(2, k, figsize=(2.1 * k, 4.6), squeeze=False)
    for j in range(k):
        room = rooms[a["room"][j]] if 0 <= a["room"][j] < len(rooms) else "?"
        ax = axes[0, j]
        ax.imshow(a["depth"][j], cmap="viridis", vmin=0, vmax=depth_max)
        ax.set_title(f"{room} v{a['view'][j]}\nlevel {a['level'][j]:g} c{a['combination'][j]}",
                     fontsize=7)
        ax = axes[1, j]
        u = a["utility_map"][j]
        ax.imshow(u, cmap="gray", vmin=0, vmax=1)
        lab = int(a["label"][j])
        if lab in ARROWS:
            dx, dy = ARROWS[lab]
            cy, cx = u.shape[0] / 2, u.shape[1] / 2
            ax.annotate("", xy=(cx + dx * 0.4 * u.shape[1], cy + dy * 0.4 * u.shape[0]),
                        xytext=(cx, cy), arrowprops=dict(color="tab:red", width=2.5,
                                                         headwidth=9))
        g = a["gains"][j]
        ax.set_xlabel("\n".join(f"{'>' if i == lab else ' '}{d}: {g[i]}"
                                for i, d in enumerate(DIRECTIONS)), fontsize=7,
                      family="monospace")
        for ax in axes[:, j]:
            ax.set_xticks([])
            ax.set_yticks([])
    axes[0, 0].set_ylabel(f"depth 0..{depth_max:g} m", fontsize=8)
    axes[1, 0].set_ylabel("utility map\n(white = unexplored)", fontsize=8)
    fig.suptitle(f"{path.name}: {k} random samples (seed {seed}); depth dark = near, "
                 "yellow = far; arrow = label (> in the gains, voxels)", fontsize=9)
    fig.tight_layout()
    out = save_png(fig, out, dpi=110)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="nbv inspect", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("shard", help="an HDF5 shard of the dataset")
    p.add_argument("--png", metavar="OUT", help="write a montage of random samples")
    p.add_argument("--samples", type=int, default=8, help="samples in the montage (default 8)")
    p.add_argument("--seed", type=int, default=0, help="montage sample seed (default 0)")
    p.add_argument("--check", action="store_true",
                   help="validate schema and values; exit 1 naming the first problem")
    args = p.parse_args(argv)
    path = Path(args.shard)
    try:
        arrays, attrs = read_shard(path, SUMMARY_KEYS)
        print(summary(path, arrays, attrs))
        if args.png:
            print(f"montage: {montage_png(args.png, path, args.samples, args.seed)}")
    except ShardError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.check:
        problems = check_shard(path)
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            print(f"error: {path}: {problems[0]}{more}", file=sys.stderr)
            return 1
        print("check: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
