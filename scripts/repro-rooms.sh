#!/usr/bin/env bash
# Reproduce every room's per-room stages in N concurrent `dvc repro` processes, one
# room each (`dvc repro <stage>@<room>`: that room's scenes, render and samples):
#
#   scripts/repro-rooms.sh [N] [STAGE]   # N concurrent rooms (default 2), STAGE
#                                        # render | samples (default)
#   dvc repro                            # then the rest, as usual
#
# DVC supports this: while a stage's command runs, `dvc repro` releases the
# repository lock and holds read locks on the stage's dependencies and write locks
# on its outputs only, so processes whose stages share no output run side by side;
# each takes the lock again (waiting for it: --wait-for-lock) to check what is out of
# date, to save its outputs to the cache and to write dvc.lock, one at a time. With cluster.scheduler set, all of them send their tasks to the
# same Dask cluster. docs/scaling.md "Many rooms at once". Exit status 123 if a room failed
# (the others still run).
set -euo pipefail

jobs="${1:-2}"
stage="${2:-samples}"
case "$jobs" in
    ''|*[!0-9]*|0) echo "usage: $0 [N >= 1] [render|samples]" >&2; exit 2 ;;
esac
case "$stage" in
    render|samples) ;;
    *) echo "usage: $0 [N >= 1] [render|samples]" >&2; exit 2 ;;
esac
python=python
[ -x .venv/bin/python ] && python=.venv/bin/python

"$python" -c 'import yaml; print("\n".join(yaml.safe_load(open("params.yaml"))["rooms"]))' \
    | xargs -P "$jobs" -I{} dvc --wait-for-lock repro "$stage@{}"
