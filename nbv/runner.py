"""One way to spread work: in this process, over local worker processes, or on a Dask
cluster (a leaf module: imports nothing of ours). Used by render, samples and explore;
results never depend on which."""

from __future__ import annotations

from typing import Callable, Literal

_SHARED: dict = {}


def _set_shared(shared) -> None:
    _SHARED["data"] = shared


def _call_shared(args):
    fn, chunk = args
    return fn(_SHARED["data"], chunk)


def map_chunks(fn: Callable, shared, chunks: list, jobs: int = 1, scheduler: str | None = None,
               progress: Callable[[int], None] | None = None,
               start_method: Literal["fork", "spawn"] = "fork") -> list:
    """``[fn(shared, chunk) for chunk in chunks]``, in order.

    In this process when ``jobs`` <= 1; over ``jobs`` worker processes otherwise
    (``fork``: ``shared`` is inherited, not pickled; ``spawn``, for libraries that do
    not survive a fork: ``shared`` is pickled once per worker); or on the Dask
    scheduler at ``scheduler`` (``shared`` is scattered to every worker once).
    ``fn`` must be a module-level function. ``progress(i)`` is called as chunk i
    finishes, in order.
    """
    tick = progress or (lambda i: None)
    if scheduler:
        from dask.distributed import Client

        with Client(scheduler) as client:
            data = client.scatter(shared, broadcast=True)
            futures = client.map(fn, [data] * len(chunks), chunks, pure=False)
            out = []
            for i, fut in enumerate(futures):
                out.append(fut.result())
                tick(i)
            return out
    if jobs <= 1:
        out = []
        for i, chunk in enumerate(chunks):
            out.append(fn(shared, chunk))
            tick(i)
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    if start_method == "fork":
        _SHARED["data"] = shared
        kw = {}
    else:
        kw = {"initializer": _set_shared, "initargs": (shared,)}
    try:
        with ProcessPoolExecutor(jobs, mp_context=mp.get_context(start_method), **kw) as pool:
            out = []
            for i, res in enumerate(pool.map(_call_shared, [(fn, c) for c in chunks])):
                out.append(res)
                tick(i)
            return out
    finally:
        _SHARED.clear()
