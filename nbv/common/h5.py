"""The one HDF5 helper of the project's four file formats (the render file
``nbv.scenes.frames``, the samples file ``nbv.history.samplefile``, the on-policy samples
file ``nbv.learn.onpolicyfile`` and the shard ``nbv.learn.shards``): a field of a schema
with its dtype and unit, the atomic write, the filters with their checksums, and the one
guard that turns h5py's errors on a damaged file into the format's error naming it.

Every file is written in the HDF5 1.10 format (``H5_LIBVER``): its object headers,
attributes and chunk indices carry checksums, so damage to metadata is an error as
damage to checksummed (Fletcher-32) data is. Each format keeps its own gzip level
(``GZIP_LEVEL`` of its module): a level is part of the file's bytes, chosen per format
by what its arrays compress to.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from nbv.common.io import atomic_path

H5_LIBVER = ("v110", "v110")
H5_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError)
"""What h5py raises on a truncated, damaged or unexpected file."""
COMPRESSIONS = ("none", "lzf", "gzip")
ROW_CHUNK = 256
"""Rows per chunk of a per-sample array of three or more dimensions (samples files)."""


@dataclass(frozen=True)
class Field:
    """One array of a schema: per-sample ``shape`` (the full shape is (N, *shape))."""

    shape: tuple[int, ...]
    dtype: type
    unit: str
    meaning: str


def filters(compression: str, level: int) -> dict:
    """``create_dataset`` keywords of a whole-file compression setting (``none``, ``lzf``
    or ``gzip`` at ``level``): byte shuffle with any compression, Fletcher-32 always."""
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression: expected one of {list(COMPRESSIONS)}, got {compression!r}")
    comp = {"none": {}, "lzf": {"compression": "lzf"},
            "gzip": {"compression": "gzip", "compression_opts": level}}[compression]
    return {**comp, "shuffle": compression != "none", "fletcher32": True}


def row_filters(a: np.ndarray, level: int, shuffle_bytes: bool = False) -> dict:
    """``create_dataset`` keywords of one array of a samples-like file: arrays of three or
    more dimensions (images, maps) gzip-compressed at ``level`` in chunks of
    ``ROW_CHUNK`` rows and byte-shuffled (single-byte ones too when ``shuffle_bytes``);
    the rest stored whole; every non-empty array checksummed."""
    big = a.ndim >= 3
    chunks = ((min(len(a), ROW_CHUNK),) + a.shape[1:] if big else a.shape) if len(a) else None
    return {"compression": "gzip" if big else None, "compression_opts": level if big else None,
            "shuffle": big and (shuffle_bytes or a.dtype.itemsize > 1), "chunks": chunks,
            "fletcher32": bool(len(a))}


@contextlib.contextmanager
def atomic_h5(path: str | Path) -> Iterator:
    """An ``h5py.File`` open for writing at a temporary path beside ``path``, renamed to
    ``path`` when the block ends without an error (removed otherwise)."""
    import h5py

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", libver=H5_LIBVER) as f:
            yield f


@contextlib.contextmanager
def read_guard(error: Callable[[str], Exception], what: str,
               passthrough: tuple[type[BaseException], ...] = ()) -> Iterator[None]:
    """Turn h5py's errors (``H5_ERRORS``) inside the block into ``error(reason)``, the
    format's error naming its file; ``passthrough``: the format's own errors, raised as
    they are (they are ValueErrors too)."""
    try:
        yield
    except passthrough:
        raise
    except H5_ERRORS as exc:
        raise error(f"unreadable or truncated {what}, or a checksum failed "
                    f"({type(exc).__name__}: {exc})") from None
