"""DVC stage ``onpolicy_start``: round r0 of the on-policy rounds (docs/pipeline.md "On-policy
rounds"): the first round's models copied from the paper-recipe ``models/<name>``
(``onpolicy.first_policies``) into ``--out-models``, and an aggregate without rounds
(``rounds.json``) at ``--out``, so that every round reads the round before it alike."""

from __future__ import annotations

from nbv.common.config import ConfigError, load_params
from nbv.common.io import atomic_dir
from nbv.learn.onpolicyfile import OnpolicyError, start_rounds
from stages._common import exit_on, stage_args


def main(argv=None) -> None:
    args, params = stage_args(__doc__, argv, load_params,
                              models="folder of the trained models (<model>/)",
                              out_models="output folder of round r0's models",
                              out="output folder of round r0's (empty) aggregate")
    with exit_on(ConfigError, OnpolicyError, OSError):
        with atomic_dir(args.out_models) as models, atomic_dir(args.out) as data:
            copied = start_rounds(args.models, params.onpolicy.first_policies, models, data)
    print(f"onpolicy r0: models {', '.join(copied) or '-'} -> {args.out_models}; "
          f"no samples yet -> {args.out}")


if __name__ == "__main__":
    main()
