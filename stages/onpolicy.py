"""DVC stage ``onpolicy@<round>``: one round of on-policy samples (docs/pipeline.md "On-policy
rounds"): the round's policies run in the training rooms from seeded starts; every
state they decide in, labelled by OracleDepth2, with its inputs and provenance
(``nbv.explore.onpolicy``, ``nbv.learn.onpolicyfile``). ``--out`` holds the previous round's aggregate
(``--previous``) plus this round's ``<round>/<room>/onpolicy.h5`` and summary."""

from __future__ import annotations

import time

from nbv.common.config import ConfigError, load_params
from nbv.common.io import atomic_dir
from nbv.explore.onpolicy import collect_round
from nbv.explore.room import ExploreError
from nbv.history.samplefile import SamplesError
from nbv.history.volume import VolumeError
from nbv.scenes.frames import FramesError
from nbv.scenes.scenefile import SceneError
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_params,
                              round="round name (a key of onpolicy.rounds)",
                              previous="the previous round's aggregate folder",
                              models="the previous round's models folder (<model>/)",
                              scenes="folder of the scene folders (<room>/)",
                              renders="folder of the render folders (<room>/)",
                              samples="folder of the samples folders (<room>/)",
                              out="output folder of this round's aggregate")
    import torch

    from nbv.learn.checkpoint import CheckpointError

    torch.set_num_threads(1)  # single-sample decisions: one thread is fastest
    t0 = time.perf_counter()
    with exit_on(ConfigError, ExploreError, SceneError, FramesError, VolumeError,
                 CheckpointError, SamplesError, OSError):
        with atomic_dir(args.out) as tmp:
            summary = collect_round(args.round, args.previous, args.models, args.scenes,
                                    args.renders, args.samples, tmp, params, progress=True)
    states = 0
    for room, s in summary["rooms"].items():
        states += s["states"]
        for name, p in s["policies"].items():
            print(f"{args.round} {room} {name:>14}: on-policy accuracy {p['onpolicy_accuracy']:.3f}, "
                  f"revisits {p['revisit_share']:.3f}, {p['states_kept']} states kept")
    seconds = time.perf_counter() - t0  # printed, not stored (same inputs, same bytes)
    print(f"onpolicy {args.round}: {states} states in {seconds:.0f} s "
          f"({seconds / max(states, 1) * 1e3:.0f} ms per state) -> {args.out}")


if __name__ == "__main__":
    main()
