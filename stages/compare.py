"""DVC stage ``compare``: does the classification score predict exploring? Joins the
evaluate stage's and the explore stage's ``metrics.json`` -> ``table.md`` (each model's
unseen-room and test F1 beside its final coverage and AUC) and ``metrics.json`` (the
same, with the Spearman rank correlations over the models) in the output folder."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from nbv.common.io import atomic_dir, write_json
from nbv.explore.compare import join, markdown
from stages._common import stage_args


def _read(path: str) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        sys.exit(f"error: {path}: unreadable metrics ({type(exc).__name__}: {exc})")


def main(argv=None) -> None:
    args, _ = stage_args(__doc__, argv,
                         classification="the evaluate stage's metrics.json",
                         exploration="the explore stage's metrics.json",
                         out="output folder")
    result = join(_read(args.classification), _read(args.exploration))
    with atomic_dir(args.out) as tmp:
        write_json(tmp / "metrics.json", result)
        (tmp / "table.md").write_text(markdown(result))
    for pair, c in result["spearman"].items():
        print(f"{pair}: rho {c['rho']} over {c['n']} models")
    print(f"{len(result['models'])} models -> {args.out}")


if __name__ == "__main__":
    main()
