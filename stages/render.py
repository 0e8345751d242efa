"""DVC stage ``render@<room>``: depth for every view of one room -> ``render.h5``."""

from __future__ import annotations

import time

from nbv.common.config_data import load_data_params, section_hash
from nbv.common.io import atomic_dir
from nbv.common.runner import ClusterError, DaskScheduler
from nbv.scenes.frames import FRAMES_FILE, write_frames
from nbv.scenes.render import choose_backend, render_views
from nbv.scenes.scenefile import SceneError, read_scene
from nbv.scenes.views import make_view_graph
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_data_params,
                              room="room name in params.yaml",
                              scene="the room's scene folder",
                              out="output folder of the room's frames")
    base, cfg = params.base, params.render
    with exit_on(SceneError):
        scene = read_scene(args.scene)
    sph = base.sphere
    graph = make_view_graph(scene.centre_m, sph.radius_m, sph.neighbour_radius_m, sph.subdivisions)
    backend = choose_backend(cfg.backend, scene.mesh)
    t0 = time.perf_counter()
    with exit_on(ClusterError):
        depth = render_views(scene.mesh, graph.T_world_cam, base.camera, base.depth_min_m,
                             base.depth_max_m, backend, cfg.pyrender_platform, cfg.jobs,
                             progress=True, desc=f"render {args.room}",
                             scheduler=DaskScheduler.from_config(params.cluster))
    seconds = time.perf_counter() - t0
    attrs = {"room": args.room, "backend": backend, "depth_min_m": base.depth_min_m,
             "depth_max_m": base.depth_max_m, "centre_m": scene.centre_m,
             "sphere_radius_m": sph.radius_m, "neighbour_radius_m": sph.neighbour_radius_m,
             "params_hash": section_hash(base)}
    with atomic_dir(args.out) as tmp:
        write_frames(tmp / FRAMES_FILE, depth, graph, base.camera, attrs, cfg.compression)
    valid = float((depth > 0).mean())
    print(f"{args.room}: {len(depth)} views in {seconds:.1f} s ({backend}), {valid:.1%} valid pixels "
          f"-> {args.out}")


if __name__ == "__main__":
    main()
