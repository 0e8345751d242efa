"""The larger configuration of issue 9 as one DVC experiment (README "The larger
configuration"): ``--rooms`` more seeded procedural training rooms (20 by default,
``room_100`` ... with seeds 100 ...) beside the default ones, whole rooms per split,
CNN2D and CNN5D trained until the validation loss stops improving, and the
exploration benchmark on the default held-out rooms.

Run from the project root on a reproduced default pipeline (its renders and samples
are reused; only the new rooms are rendered):

    .venv/bin/python scripts/large.py [--rooms 20] [--name large] [--dry]
                                      [--set KEY=VALUE ...]
    make large

Calls only DVC: ``dvc exp run --temp -n NAME -S ...`` (a temporary copy of the
workspace; the workspace itself is left as it is), then ``dvc exp show`` lists it
with its metrics; ``dvc exp apply NAME`` brings its results into the workspace.
``--dry`` prints the command and the parameters it gives, and checks them
(``nbv.config.load_params``) without running anything. The last line printed is one
line of JSON: {"name", "wall_s", "overrides"}.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nbv.ablations import NO_ROUNDS  # noqa: E402
from nbv.config import load_params  # noqa: E402

BIN = os.path.dirname(sys.executable)  # the venv's dvc runs the stages, as in make
os.environ["PATH"] = f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"
os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

FIRST_SEED = 100
"""The new rooms' generator seeds: FIRST_SEED, FIRST_SEED + 1, ... (room_<seed>)."""

RECIPE = {
    "train.models": "[CNN2D,CNN5D]",
    "train.epochs": "10",
    "train.patience": "2",
    "train.select": "val_loss",
    "train.max_train_samples": "24000",
    "train.max_val_samples": "6000",
    "dataset.split_by": "room",
    "dataset.cap_per_class": "25000",
    "explore.strategies": "[Random,BaseGain,OracleDepth2,CNN2D,CNN5D]",
}
"""What the larger configuration changes besides the rooms: the two models of the
targets, the paper's SGD until the validation loss stops improving (2 epochs without a
lower one; kept epoch: the lowest loss; at most 10 epochs, about 30 min a model here), a
seeded 24,000-sample training subset (4x the default's) drawn from every training room,
whole rooms per split, at most 25,000 samples per class in the dataset (about 100,000:
all of 23 rooms would be about 450,000, some 14 GB in memory for a model's two
channels, and a dataset stage of many minutes for samples training never reads), and
the strategies the targets compare. No on-policy round (it would run in every
training room)."""


def overrides(raw: dict, n_rooms: int) -> list[str]:
    """The ``-S`` overrides, in order, for ``n_rooms`` new training rooms."""
    new = [f"room_{FIRST_SEED + k}" for k in range(n_rooms)]
    clash = set(new) & (set(raw["rooms"]) | set(raw["scenes"]["procedural_rooms"]))
    if clash:
        raise SystemExit(f"error: params.yaml already has rooms {sorted(clash)}")
    rooms = [*raw["rooms"], *new]
    train = [*raw["dataset"]["train_rooms"], *new]
    out = [f"rooms=[{','.join(rooms)}]", f"dataset.train_rooms=[{','.join(train)}]",
           *(f"+scenes.procedural_rooms.{r}={{seed:{FIRST_SEED + k},shape:auto}}"
             for k, r in enumerate(new)),
           *NO_ROUNDS]
    return out + [f"{k}={v}" for k, v in RECIPE.items()]


def check(overrides_: list[str]) -> None:
    """Apply the overrides to a copy of params.yaml as DVC does and load it (strict)."""
    from dvc.utils.hydra import apply_overrides

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "params.yaml"
        shutil.copy(ROOT / "params.yaml", path)
        apply_overrides(str(path), overrides_)
        load_params(path)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rooms", type=int, default=20, help="new procedural training rooms")
    p.add_argument("--name", default="large", help="the experiment's name")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                   help="more -S overrides, applied last")
    p.add_argument("--dry", action="store_true", help="print and check; run nothing")
    args = p.parse_args(argv)
    if args.rooms < 0:
        p.error("--rooms: must be >= 0")
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    sets = overrides(raw, args.rooms) + list(args.set)
    check(sets)
    cmd = ["dvc", "exp", "run", "--temp", "-n", args.name, *[a for o in sets for a in ("-S", o)]]
    print(" ".join(cmd), flush=True)
    wall = None
    if not args.dry:
        t0 = time.monotonic()
        out = subprocess.run([shutil.which("dvc") or "dvc", *cmd[1:]], cwd=ROOT)
        wall = round(time.monotonic() - t0, 1)
        if out.returncode:
            sys.exit(f"error: the experiment failed (exit {out.returncode}) after {wall} s")
    print(json.dumps({"name": args.name, "wall_s": wall, "overrides": sets}))


if __name__ == "__main__":
    main()
