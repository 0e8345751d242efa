"""What every stage module shares: argument parsing, parameter loading, error exits."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from typing import Any, Callable, Iterator

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

from nbv.common.config_data import ConfigError  # noqa: E402


def stage_args(description: str, argv=None, load: Callable[[str], Any] | None = None,
               optional: dict[str, str] | None = None,
               **options: str) -> tuple[argparse.Namespace, Any]:
    """Parse ``--params`` (default params.yaml) and one required ``--<name>`` option per
    keyword (``out="output folder"``: ``--out``, its help text) and one optional
    ``--<name>`` (default None) per entry of ``optional``, then load the
    parameters with ``load`` (``nbv.common.config_data.load_data_params`` for the data stages,
    ``nbv.common.config.load_params`` for the others; None: a stage that reads none), exiting
    with the error (naming the key) when they are invalid.

    The stage passes its loader so that its import closure (its DVC deps) holds only
    the configuration code it reads."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--params", default="params.yaml", help="parameter file (default: params.yaml)")
    for name, help_text in options.items():
        p.add_argument("--" + name.replace("_", "-"), required=True, help=help_text)
    for name, help_text in (optional or {}).items():
        p.add_argument("--" + name.replace("_", "-"), default=None, help=help_text)
    args = p.parse_args(argv)
    if load is None:
        return args, None
    try:
        return args, load(args.params)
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
