"""DVC stage ``houses_procedural@<house>``: a seeded procedural house
(``scenes.procedural_houses``, ``nbv.scenes.procedural_houses``) -> the folder a mesh house's
stage writes (``stages.houses``): its mesh, its centres proposed room by room on every
storey in ``house.json``, and ``plan.png``."""

from __future__ import annotations

from nbv.common.config_data import load_data_params
from nbv.scenes.procedural_houses import build_procedural_house
from nbv.scenes.scenefile import SceneError
from stages._common import exit_on, stage_args
from stages.houses import write_and_report


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_data_params,
                              house="house name in params.yaml (scenes.procedural_houses)",
                              out="output folder of the house")
    with exit_on(SceneError):
        house = build_procedural_house(args.house, params)
    write_and_report(house, args.house, args.out, params)


if __name__ == "__main__":
    main()
