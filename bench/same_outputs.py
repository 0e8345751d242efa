"""Do two revisions of the code write the same outputs? Builds the tiny project
(tests/tiny_project.py) from each revision's own tree, in other folders, and compares
every output hash of the two ``dvc.lock`` files; for a change that claims to change no
output (a refactoring, a move), run it on the commit before and after.

Outputs that measure the machine (``eval/exploration/timing.*``) are left out; an
output only one revision declares is listed, not compared. Ends with one line of JSON.

    .venv/bin/python bench/same_outputs.py --base REV [--head REV]   (head: HEAD)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
MACHINE = ("eval/exploration/timing.md", "eval/exploration/timing.json")


def export(rev: str, dest: Path) -> Path:
    """The tree of ``rev`` in ``dest`` (git archive: tracked files only)."""
    dest.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", rev], cwd=ROOT, check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def tiny_outs(tree: Path, work: Path) -> tuple[dict[str, str], float]:
    """({output path: hash} of the tiny project built from ``tree``, seconds)."""
    t0 = time.monotonic()
    subprocess.run([sys.executable, str(tree / "tests" / "tiny_project.py"), str(work)],
                   cwd=tree, check=True, capture_output=True)
    lock = yaml.safe_load((work / "dvc.lock").read_text())["stages"]
    outs = {o["path"]: o["md5"] for v in lock.values() for o in v.get("outs", [])}
    return {k: v for k, v in outs.items() if k not in MACHINE}, time.monotonic() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--base", required=True, help="the revision before")
    p.add_argument("--head", default="HEAD", help="the revision after (default HEAD)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        result = {}
        outs = {}
        for name, rev in (("base", args.base), ("head", args.head)):
            tree = export(rev, tmp / f"{name}_tree")
            outs[name], seconds = tiny_outs(tree, tmp / f"{name}_project")
            result[f"{name}_s"] = round(seconds, 1)
            print(f"{name} ({rev}): {len(outs[name])} outputs in {seconds:.0f} s", flush=True)
    common = sorted(set(outs["base"]) & set(outs["head"]))
    differ = [k for k in common if outs["base"][k] != outs["head"][k]]
    result.update(base=args.base, head=args.head, compared=len(common), differ=differ,
                  only_base=sorted(set(outs["base"]) - set(outs["head"])),
                  only_head=sorted(set(outs["head"]) - set(outs["base"])),
                  identical=not differ)
    for k in differ:
        print(f"differs: {k}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
