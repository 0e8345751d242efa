"""``make smoke``: the tiny project end to end (scenes to exploration) in a few minutes.

Builds the project with tiny parameters (tests/tiny_project.py: 80 x 60 pixels, 42
views, room_000 to train, the MORSE apartment to explore) in a folder of its own as a
git + DVC repository, runs ``dvc repro`` there and prints where the outputs are and how
to look at them. The same project is what the end-to-end tests build.

    .venv/bin/python scripts/smoke.py [--out smoke]   # the folder is replaced
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests import tiny_project  # noqa: E402


def guide(work: Path, seconds: float) -> str:
    """What the run made, where, and the commands that show it."""
    shard = sorted((work / "data" / "dataset" / "train").glob("*.h5"))[0].relative_to(work)
    return f"""The tiny project ran end to end in {seconds / 60:.1f} min: {work}
  data/scenes, data/renders, data/samples   the rooms, their depth and their samples
  data/dataset/{{train,val,test}}            the balanced HDF5 shards
  models/<model>, models_onpolicy/r1        the trained CNNs (and the on-policy round's)
  eval/classification/table.md             Table 1 of this run
  eval/exploration/coverage.png            coverage over steps per strategy
  eval/exploration/findings.md             the exploration report
Look at them (from {work}):
  dvc metrics show                          every metric of the run
  dvc plots show                            the exploration curves as HTML
  nbv show-sample room_000 100              one sample and its history's coverage (PNG)
  nbv inspect {shard}   counts, balance, provenance of a shard"""


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=str(ROOT / "smoke"), help="folder (replaced; default smoke/)")
    args = p.parse_args(argv)
    work = Path(args.out).resolve()
    if work.exists():
        shutil.rmtree(work)
    t0 = time.monotonic()
    print(f"building the tiny project in {work} and running dvc repro ...", flush=True)
    tiny_project.repro(tiny_project.make(work))
    print(guide(work, time.monotonic() - t0))


if __name__ == "__main__":
    main()
