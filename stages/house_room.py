"""DVC stage ``scenes_house@<house>_<k>``: one room of a house, the house's mesh with its
capture centre k (from the houses stage's folder) -> ``mesh.ply`` + ``scene.json``, the
scene folder every later stage reads, as for any other room."""

from __future__ import annotations

from nbv.common.config_data import load_data_params
from nbv.common.io import atomic_dir
from nbv.scenes.houses import house_room_scene
from nbv.scenes.scenefile import SceneError, write_scene
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_data_params,
                              room="house room name (scenes.house_rooms)",
                              house="the house's folder (the houses stage's output)",
                              out="output folder of the room's scene")
    with exit_on(SceneError):
        scene = house_room_scene(args.room, params, args.house)
    with atomic_dir(args.out) as tmp:
        write_scene(scene, tmp)
    print(f"{args.room}: centre {scene.provenance['house_centre']} of "
          f"{scene.provenance['house']}, {scene.provenance['centre_m']} -> {args.out}")


if __name__ == "__main__":
    main()
