"""DVC stage ``samples@<room>``: histories, utility maps and OracleDepthK labels of one room
(K = ``samples.lookahead``); the file records the design settings that differ from
their implied values (``nbv.common.design``)."""

from __future__ import annotations

import time
from dataclasses import replace

from nbv.common import design
from nbv.common.config_data import load_data_params, section_hash
from nbv.common.io import atomic_dir, write_json
from nbv.common.runner import ClusterError, DaskScheduler
from nbv.history.room_volume import DOME_FILE, room_volume, write_dome
from nbv.history.samplefile import SAMPLES_FILE, write_samples
from nbv.history.samples import build_room_samples, summarise
from nbv.history.volume import VolumeError
from nbv.scenes.frames import FRAMES_FILE, FramesError, read_frames
from nbv.scenes.scenefile import SceneError, read_scene
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_data_params,
                              room="room name in params.yaml",
                              scene="the room's scene folder",
                              render="the room's render folder",
                              out="output folder of the room's samples")
    base, cfg = params.base, params.samples
    scheduler = DaskScheduler.from_config(params.cluster)  # None: this machine, cfg.jobs
    t0 = time.perf_counter()
    with exit_on(SceneError, FramesError, VolumeError, ClusterError):
        scene = read_scene(args.scene)
        frames = read_frames(f"{args.render}/{FRAMES_FILE}")
        vol = room_volume(frames, scene.bounds_m, base, cfg, progress=True, scheduler=scheduler)
        arrays = build_room_samples(args.room, frames, vol, base, cfg, progress=True,
                                    scheduler=scheduler)
    summary = summarise(arrays, vol)
    seconds = round(time.perf_counter() - t0, 1)  # printed, not stored: outputs are
    # a function of their inputs and parameters (docs/reproducibility.md "Same inputs, same bytes")
    attrs = {"room": args.room, "n_views": frames.graph.n_views, "seed": base.seed,
             # samples.jobs hashed as 1: how many workers ran never changes the arrays
             "params_hash": section_hash(replace(cfg, jobs=1), design.IMPLIED)
             + section_hash(base),
             "depth_max_m": base.depth_max_m, **design.recorded(design.data_settings(cfg))}
    with atomic_dir(args.out) as tmp:
        write_samples(tmp / SAMPLES_FILE, arrays, attrs)
        write_dome(tmp / DOME_FILE, vol)
        write_json(tmp / "summary.json", summary)
    print(f"{args.room}: {summary['samples']} samples {summary['per_class']}, "
          f"{summary['all_zero']} all-zero, in {seconds} s -> {args.out}")


if __name__ == "__main__":
    main()
