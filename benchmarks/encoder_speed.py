"""Encoder training throughput: the real training step vs the bare network on random tensors.

    python benchmarks/encoder_speed.py                 # cpu scale (recipes/configs/encoder_cpu.yaml)
    python benchmarks/encoder_speed.py --scale paper   # ResNet50 at 244 px (use a GPU)

For each stage it times, in the same process and interleaved block by block (so load changes on a
shared machine hit both alike):
  train  Trainer.train_step: gather uint8 frames, move to device, Task-Performer Mixup, view
         augmentation(s), normalisation, forward, loss, backward, Adam step;
  bare   the same network, loss, backward and Adam step on ready-made random tensors at model size;
  backbone (info) the backbone alone, forward + backward on random tensors.
overhead_ratio = bare images/s / train images/s, i.e. what the data pipeline costs (target <= 1.2).
A ConLoss image counts once although it is encoded twice (two views), in train and bare alike.
The last line is one JSON object.
"""

from __future__ import annotations

from data_tools.cli import parse_config

# isort: split

import argparse
import json
import statistics
from pathlib import Path

import torch
import torch.nn.functional as F
from bench_common import timed  # benchmarks/ is the script's folder

from ucmr_policy.constants import NUM_CLASSES
from ucmr_policy.encoders.simsiam import simsiam_loss
from ucmr_policy.encoders.train import EncoderTrainConfig, Trainer
from ucmr_policy.testing.synthetic_encoder_data import SyntheticEncoderDataConfig, make_synthetic_training_set

REPO = Path(__file__).resolve().parents[1]
TARGET = 1.2


def bench_stage(trainer: Trainer, stage: str, steps: int, warmup: int, block: int) -> dict:
    cfg, device, model = trainer.cfg, trainer.device, trainer.model
    bs = getattr(cfg, stage).batch_size
    step_module, optimizer = trainer.make_stage(stage)
    step_module, optimizer = trainer.acc.prepare(step_module, optimizer)
    model.train()
    gen = torch.Generator(device=device).manual_seed(0)
    order = torch.randperm(len(trainer.images), generator=torch.Generator().manual_seed(0))
    size = cfg.model.image_size
    rand = [torch.randn(bs, 3, size, size, device=device) for _ in range(2)]
    labels = torch.randint(0, NUM_CLASSES, (bs,), device=device)
    cursor = {"i": 0}

    def train_step():
        i = cursor["i"] % (len(order) // bs)
        cursor["i"] += 1
        trainer.train_step(step_module, optimizer, order[i * bs : (i + 1) * bs], gen)

    def bare_step():
        with trainer.acc.autocast():
            if stage == "con":
                p1, p2, z1, z2 = model.simsiam_head(model.encode(rand[0]), model.encode(rand[1]))
                loss = simsiam_loss(p1, p2, z1, z2)
            else:
                loss = F.cross_entropy(model.classifier(model.encode(rand[0])), labels)
        optimizer.zero_grad(set_to_none=True)
        trainer.acc.backward(loss)
        optimizer.step()

    def backbone_step():
        with trainer.acc.autocast():
            out = model.backbone(rand[0])
        out.float().square().mean().backward()

    for _ in range(warmup):
        train_step(), bare_step(), backbone_step()
    times = {"train": [], "bare": [], "backbone": []}
    fns = {"train": train_step, "bare": bare_step, "backbone": backbone_step}
    done = 0
    while done < steps:
        n = min(block, steps - done)
        for name, fn in fns.items():
            times[name] += [timed(fn, device) for _ in range(n)]
        done += n
    model.zero_grad(set_to_none=True)
    per_s = {k: bs / statistics.median(v) for k, v in times.items()}
    return {
        "batch_size": bs,
        "train_images_per_s": per_s["train"],
        "bare_images_per_s": per_s["bare"],
        "backbone_only_images_per_s": per_s["backbone"],
        "overhead_ratio": per_s["bare"] / per_s["train"],
        "train_step_ms_median": 1000 * statistics.median(times["train"]),
        "bare_step_ms_median": 1000 * statistics.median(times["bare"]),
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", default="cpu", help="recipes/configs/encoder_<scale>.yaml")
    ap.add_argument("--steps", type=int, default=24, help="timed steps per variant and stage")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--block", type=int, default=4, help="steps per variant before switching")
    ap.add_argument("--num_threads", type=int, default=None)
    ap.add_argument("--cpu", action="store_true", help="force CPU")
    args = ap.parse_args(argv)
    config_path = REPO / f"recipes/configs/encoder_{args.scale}.yaml"
    cfg = parse_config(EncoderTrainConfig, ["--config_path", str(config_path)])
    cfg.progress, cfg.cpu, cfg.num_threads = False, args.cpu, args.num_threads
    cfg.output_dir = "/tmp/encoder_speed_unused"  # nothing is written: no epoch is run
    n_frames = 4 * max(cfg.con.batch_size, cfg.crom.batch_size)
    per_ep = 16
    data = make_synthetic_training_set(
        SyntheticEncoderDataConfig(
            image_size=cfg.model.image_size,
            episodes_per_performer=n_frames // (2 * per_ep) + 2,
            frames_per_episode=per_ep,
            aux_per_performer=64,
        )
    )
    trainer = Trainer(cfg, data)
    stages = {s: bench_stage(trainer, s, args.steps, args.warmup, args.block) for s in ("con", "crom")}
    for s, r in stages.items():
        print(
            f"{s:5s} batch {r['batch_size']:3d}: train {r['train_images_per_s']:8.1f} img/s | "
            f"bare {r['bare_images_per_s']:8.1f} img/s | "
            f"backbone-only {r['backbone_only_images_per_s']:8.1f} img/s | "
            f"overhead x{r['overhead_ratio']:.3f}"
        )
    result = {
        "benchmark": "encoder_speed",
        "scale": args.scale,
        "device": str(trainer.device),
        "torch_threads": torch.get_num_threads(),
        "backbone": cfg.model.backbone,
        "image_size": cfg.model.image_size,
        "train_images_per_s": stages["con"]["train_images_per_s"],
        "bare_images_per_s": stages["con"]["bare_images_per_s"],
        "overhead_ratio": max(r["overhead_ratio"] for r in stages.values()),
        "target_overhead_ratio": TARGET,
        "meets_target": all(r["overhead_ratio"] <= TARGET for r in stages.values()),
        "stages": stages,
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
