"""Training throughput of one optimiser step (forward + backward + AdamW), as `trailnav train` runs it.

Prints one JSON line: images/s (median over steps after warm-up) per precision/memory-format variant, and the
cost of the batched augmentation. Usage: python benchmarks/bench_train.py [--arch trailnet] [--batch 32]
[--steps 6] [--threads N] [--variants bf16-cl,fp32]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import torch

from trailnav import nets
from trailnav.learn.augment import AUGMENT_PRESETS, augment
from trailnav.learn.loss import LOSS_PRESETS, trailnet_loss


def bench_variant(arch: str, batch: int, steps: int, bf16: bool, channels_last: bool) -> float:
    model = nets.build(arch, seed=0).train()
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    model = model.to(memory_format=fmt)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(batch, 3, 180, 320, generator=g) * 255).contiguous(memory_format=fmt)
    vo = torch.randint(0, 3, (batch,), generator=g)
    lo = torch.randint(0, 3, (batch,), generator=g)
    times = []
    for _ in range(steps + 2):
        t = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            logits = model(x)
        loss = trailnet_loss(logits.float(), vo, lo, LOSS_PRESETS["paper"],
                             ("vo", "lo") if logits.shape[1] == 6 else ("vo",))["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t)
    return batch / statistics.median(times[2:])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arch", default="trailnet")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--variants", default="bf16-cl,fp32")
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    result = {"bench": "train_step", "arch": a.arch, "batch": a.batch, "threads": torch.get_num_threads(),
              "machine": f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} threads",
              "images_per_s": {}}
    for v in a.variants.split(","):
        result["images_per_s"][v] = round(bench_variant(a.arch, a.batch, a.steps, v.startswith("bf16"),
                                                        v.endswith("-cl")), 2)
    x = torch.rand(a.batch, 3, 180, 320) * 255
    lab = torch.zeros(a.batch, dtype=torch.long)
    t = time.perf_counter()
    for i in range(3):
        augment(x, lab, lab, AUGMENT_PRESETS["paper"], torch.Generator().manual_seed(i))
    result["augment_ms_per_batch"] = round((time.perf_counter() - t) / 3 * 1000, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
