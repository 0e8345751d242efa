"""What every stage module shares: argument parsing, parameter loading, error exits."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from typing import Iterator

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

from nbv.config import ConfigError, Params, load_params  # noqa: E402


def stage_args(description: str, argv=None, load: bool = True,
               **options: str) -> tuple[argparse.Namespace, Params | None]:
    """Parse ``--params`` (default params.yaml) and one required ``--<name>`` option per
    keyword (``out="output folder"``: ``--out``, its help text), then load the
    parameters (unless ``load`` is False: a stage that reads none), exiting with the
    error (naming the key) when they are invalid."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--params", default="params.yaml", help="parameter file (default: params.yaml)")
    for name, help_text in options.items():
        p.add_argument("--" + name.replace("_", "-"), required=True, help=help_text)
    args = p.parse_args(argv)
    if not load:
        return args, None
    try:
        return args, load_params(args.params)
    except ConfigError as exc:
        sys.exit(f"error: {exc}")


@contextlib.contextmanager
def exit_on(*errors: type[BaseException]) -> Iterator[None]:
    """Turn the library's expected errors (bad input: they name the file or key) into
    ``error: ...`` and exit status 1, without a traceback."""
    try:
        yield
    except errors as exc:
        sys.exit(f"error: {exc}")
