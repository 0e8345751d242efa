"""Benchmark of the CNN models on this machine's CPU: training throughput and
single-sample inference latency.

- training: samples/s of SGD steps (the training loop's: channels-last, cross-entropy,
  lr 1e-3, momentum 0.9) at batch 128 on synthetic inputs, timed over a few batches
  after warm-up, with torch's default thread count (one per core) or ``--threads``;
- inference: median latency of one (1, C, 64, 64) sample over >= 50 runs on one
  thread, ``model.eval()`` under ``torch.inference_mode``, for the network as trained
  and for ``nbv.learn.nets.for_inference`` (batch norm folded, channels-last), which is what
  ``infer_ms_single`` reports (target: under 2 ms).

Prints one line per model, then one line of JSON:
``{"train_samples_per_s": {...}, "infer_ms_single": {...}}``.

Run: ``.venv/bin/python bench/train.py`` (about a minute).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch
import torch.nn.functional as F

from nbv.common.names import CNN_MODELS
from nbv.learn.inputs import n_channels
from nbv.learn.nets import for_inference, make_model


def train_throughput(model: str, batch: int, warmup: int, steps: int, threads: int) -> float:
    torch.set_num_threads(threads)
    rng = np.random.default_rng(0)
    net = make_model(model).to(memory_format=torch.channels_last).train()
    opt = torch.optim.SGD(net.parameters(), lr=1e-3, momentum=0.9)
    x = torch.from_numpy(rng.random((batch, n_channels(model), 64, 64), dtype=np.float32))
    x = x.contiguous(memory_format=torch.channels_last)
    y = torch.from_numpy(rng.integers(0, 4, batch))
    for i in range(warmup + steps):
        if i == warmup:
            t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        F.cross_entropy(net(x), y).backward()
        opt.step()
    return batch * steps / (time.perf_counter() - t0)


def latency_ms(net: torch.nn.Module, x: torch.Tensor, runs: int) -> float:
    torch.set_num_threads(1)
    times = []
    with torch.inference_mode():
        for _ in range(10):
            net(x)
        for _ in range(runs):
            t0 = time.perf_counter()
            net(x)
            times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--runs", type=int, default=200, help="inference runs (median)")
    p.add_argument("--threads", type=int, default=torch.get_num_threads(),
                   help="training threads (default: torch's, one per core)")
    args = p.parse_args(argv)
    torch.manual_seed(0)  # benchmark weights: any values do
    train, infer = {}, {}
    for model in CNN_MODELS:
        train[model] = round(train_throughput(model, args.batch, args.warmup, args.steps,
                                              args.threads), 1)
        net = make_model(model).eval()
        x = torch.rand(1, n_channels(model), 64, 64)
        plain = latency_ms(net, x, args.runs)
        fast = latency_ms(for_inference(net), x.contiguous(memory_format=torch.channels_last),
                          args.runs)
        infer[model] = round(fast, 3)
        print(f"{model:12s} train {train[model]:7.1f} samples/s (batch {args.batch}, "
              f"{args.threads} threads) | inference 1 thread: {fast:.3f} ms "
              f"(as trained, eval: {plain:.3f} ms)", flush=True)
    print(json.dumps({"train_samples_per_s": train, "infer_ms_single": infer}))


if __name__ == "__main__":
    main()
