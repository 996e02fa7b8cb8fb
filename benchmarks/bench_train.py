"""Benchmark: training images per second and inference time per image of the learning models.

Run: ``python benchmarks/bench_train.py [--models grconv,alexnet] [--size 224] [--batch 8]
[--input rgbd] [--iterations 5] [--devices cpu,cuda] [--threads N]``

Each model at its default input size (or ``--size``) trains on random images with random grasp
rectangles (the cost of a step does not depend on the pixels), with the optimiser the trainer uses
(``jacquard.learn.train.OPTIMIZERS``); one warm-up step is left out of the timing. Inference is
``model.predict`` (top-1 rectangles, peak finding included) on one batch, per image. Data loading
is not included: ``jacquard train`` adds it (the dataset reads, resizes and augments each image).
CUDA is measured when torch sees a GPU (and synchronised before every clock read).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from jacquard.config.learn import DEFAULT_INPUT_SIZE
from jacquard.learn.data import Batch
from jacquard.learn.models import build_model
from jacquard.learn.train import make_optimizer

CHANNELS = {"rgb": 3, "depth": 1, "rgbd": 4}


def random_batch(batch: int, channels: int, size: int, rng: np.random.Generator) -> Batch:
    images = torch.from_numpy(rng.normal(0, 0.3, (batch, channels, size, size)).astype(np.float32))
    grasps = []
    for _ in range(batch):
        n = int(rng.integers(5, 30))
        g = np.column_stack([rng.uniform(0.3, 0.7, n) * size, rng.uniform(0.3, 0.7, n) * size,
                             rng.uniform(-90, 90, n), rng.uniform(0.1, 0.3, n) * size,
                             rng.uniform(0.05, 0.1, n) * size])
        grasps.append(g)
    return Batch(images, grasps, [None] * batch, [])


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def bench(name: str, input_kind: str, size: int, batch: int, iterations: int,
          device: torch.device) -> dict:
    torch.manual_seed(0)
    model = build_model(name, input_kind, size).to(device)
    optimizer, _ = make_optimizer(model)
    data = random_batch(batch, CHANNELS[input_kind], size, np.random.default_rng(0))
    data.images = data.images.to(device)
    model.train()
    times = []
    for i in range(iterations + 1):
        sync(device)
        t0 = time.perf_counter()
        loss = model.loss(data)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        sync(device)
        if i:  # the first step warms up allocators and kernels
            times.append(time.perf_counter() - t0)
    predict = []
    for i in range(3):
        sync(device)
        t0 = time.perf_counter()
        model.predict(data.images)
        sync(device)
        if i:
            predict.append(time.perf_counter() - t0)
    step = float(np.median(times))
    return {"model": name, "device": str(device), "size": size, "batch": batch,
            "parameters": sum(p.numel() for p in model.parameters()),
            "train_images_per_s": batch / step, "step_s": step,
            "inference_ms_per_image": 1000 * float(np.median(predict)) / batch}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="grconv,alexnet")
    ap.add_argument("--size", type=int, default=None, help="input px (default: each model's default)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--input", default="rgbd")
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--devices", default="cpu,cuda")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    wanted = args.devices.split(",")
    devices = [d for d in wanted if d == "cpu" or (d == "cuda" and torch.cuda.is_available())]
    rows = []
    for dev in devices:
        for name in args.models.split(","):
            size = args.size or DEFAULT_INPUT_SIZE[name]
            rows.append(bench(name, args.input, size, args.batch, args.iterations, torch.device(dev)))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads"
          + (f", GPU {torch.cuda.get_device_name(0)}" if "cuda" in devices else ""))
    head = f"{'model':8} {'device':6} {'input':>6} {'batch':>5} {'params':>10} {'train img/s':>12} " \
           f"{'step s':>8} {'infer ms/img':>13}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['model']:8} {r['device']:6} {r['size']:>6} {r['batch']:>5} {r['parameters']:>10,} "
              f"{r['train_images_per_s']:>12.2f} {r['step_s']:>8.3f} {r['inference_ms_per_image']:>13.2f}")


if __name__ == "__main__":
    main()
