"""DVC stage ``scenes_*@<room>``: build one room and write ``mesh.ply`` + ``scene.json``."""

from __future__ import annotations

from nbv.common.config_data import load_data_params
from nbv.common.io import atomic_dir
from nbv.scenes.build import SceneError, build_scene, write_scene
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_data_params,
                              room="room name in params.yaml",
                              out="output folder of the room's scene")
    with exit_on(SceneError):
        scene = build_scene(args.room, params)
    with atomic_dir(args.out) as tmp:
        write_scene(scene, tmp)
    prov = scene.provenance
    winding = prov.get("winding")
    if winding and winding["decided"] == "flip":
        print(f"{args.room}: faces flipped (winding: {winding['setting']}; "
              f"{1 - winding['front_vote']:.0%} of the probe points saw mostly back faces)")
    print(f"{args.room}: {prov['n_faces']} faces, centre {prov['centre_m']} -> {args.out}")


if __name__ == "__main__":
    main()
