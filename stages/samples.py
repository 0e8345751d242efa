"""DVC stage ``samples@<room>``: histories, utility maps and OracleDepth2 labels of one room."""

from __future__ import annotations

import sys
import time

from stages._common import params_or_exit, parser

from nbv.config import section_hash
from nbv.frames import FRAMES_FILE, FramesError, read_frames
from nbv.io import atomic_dir, write_json
from nbv.samplefile import SAMPLES_FILE, write_samples
from nbv.room_volume import DOME_FILE, room_volume, write_dome
from nbv.samples import build_room_samples, summarise
from nbv.scenes import SceneError, read_scene
from nbv.volume import VolumeError


def main(argv=None) -> None:
    p = parser(__doc__)
    p.add_argument("--room", required=True, help="room name in params.yaml")
    p.add_argument("--scene", required=True, help="the room's scene folder")
    p.add_argument("--render", required=True, help="the room's render folder")
    p.add_argument("--out", required=True, help="output folder of the room's samples")
    args = p.parse_args(argv)
    params = params_or_exit(args.params)
    base, cfg = params.base, params.samples
    t0 = time.perf_counter()
    try:
        scene = read_scene(args.scene)
        frames = read_frames(f"{args.render}/{FRAMES_FILE}")
        vol = room_volume(frames, scene.bounds_m, base, cfg, progress=True)
    except (SceneError, FramesError, VolumeError) as exc:
        sys.exit(f"error: {exc}")
    arrays = build_room_samples(args.room, frames, vol, base, cfg, progress=True)
    summary = summarise(arrays, vol)
    summary["seconds"] = round(time.perf_counter() - t0, 1)
    attrs = {"room": args.room, "n_views": frames.graph.n_views, "seed": base.seed,
             "params_hash": section_hash(cfg) + section_hash(base),
             "depth_max_m": base.depth_max_m}
    with atomic_dir(args.out) as tmp:
        write_samples(tmp / SAMPLES_FILE, arrays, attrs)
        write_dome(tmp / DOME_FILE, vol)
        write_json(tmp / "summary.json", summary)
    print(f"{args.room}: {summary['samples']} samples {summary['per_class']}, "
          f"{summary['all_zero']} all-zero, in {summary['seconds']} s -> {args.out}")


if __name__ == "__main__":
    main()
