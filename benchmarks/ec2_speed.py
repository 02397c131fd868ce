"""EC² referential-game training throughput: the real speaker + listener step vs the bare transformers.

    python benchmarks/ec2_speed.py                 # cpu scale (recipes/configs/ec2_cpu.yaml)
    python benchmarks/ec2_speed.py --scale paper   # the appendix's 8 x 16 x 512 GPT (use a GPU)

Both variants start from (B, 20, frame_dim) frame features (the frame encoder is the same network
in both and is left out), in the same process, interleaved block by block:
  game  EC2Model.referential_loss: the speaker generates max_tokens tokens one at a time (the GPT
        runs once per token, over the frames and the tokens so far), straight-through Gumbel,
        token embeddings, the listener over the message and the videos, InfoNCE, backward, Adam;
  bare  the same two GPTs, forward + backward on random tensors of exactly the sequence lengths
        the game runs them at (20, 21, ..., 29 for the speaker, 10 for the listener), Adam.
overhead_ratio = game step time / bare step time: what the game's glue costs on top of the
transformer compute it cannot avoid (target <= 1.3). The last line is one JSON object.
"""

from __future__ import annotations

from data_tools.cli import parse_config

# isort: split

import argparse
import json
import statistics
from pathlib import Path

import torch
from bench_common import timed  # benchmarks/ is the script's folder

from ucmr_policy.fewshot.ec2 import EC2Model
from ucmr_policy.fewshot.ec2_train import EC2TrainConfig

REPO = Path(__file__).resolve().parents[1]
TARGET = 1.3


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", default="cpu", help="recipes/configs/ec2_<scale>.yaml")
    ap.add_argument("--steps", type=int, default=20, help="timed steps per variant")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--block", type=int, default=4, help="steps per variant before switching")
    args = ap.parse_args(argv)
    cfg = parse_config(EC2TrainConfig, ["--config_path", str(REPO / f"recipes/configs/ec2_{args.scale}.yaml")])
    c, b = cfg.model, cfg.game.batch_size
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    torch.manual_seed(0)
    model = EC2Model(c).to(device).train()
    params = [*model.speaker.parameters(), *model.listener.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.game.lr)
    frames = torch.randn(b, c.video_frames, c.frame_dim, device=device)
    speaker_inputs = [torch.randn(b, c.video_frames + t, c.width, device=device) for t in range(c.max_tokens)]
    listener_input = torch.randn(b, c.max_tokens, c.width, device=device)

    def game_step():
        loss, _ = model.referential_loss(frames)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def bare_step():
        loss = sum(model.speaker.gpt(x)[:, -1].square().mean() for x in speaker_inputs)
        loss = loss + model.listener.gpt(listener_input, causal=False).square().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    fns = {"game": game_step, "bare": bare_step}
    for _ in range(args.warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    done = 0
    while done < args.steps:
        n = min(args.block, args.steps - done)
        for name, fn in fns.items():
            times[name] += [timed(fn, device) for _ in range(n)]
        done += n
    median = {k: statistics.median(v) for k, v in times.items()}
    ratio = median["game"] / median["bare"]
    print(f"batch {b}: game {1000 * median['game']:.1f} ms/step | bare {1000 * median['bare']:.1f} ms/step | "
          f"overhead x{ratio:.3f}")  # fmt: skip
    result = {
        "benchmark": "ec2_speed",
        "scale": args.scale,
        "device": str(device),
        "torch_threads": torch.get_num_threads(),
        "batch_size": b,
        "layers": c.layers,
        "heads": c.heads,
        "width": c.width,
        "max_tokens": c.max_tokens,
        "game_videos_per_s": b / median["game"],
        "bare_videos_per_s": b / median["bare"],
        "game_step_ms_median": 1000 * median["game"],
        "bare_step_ms_median": 1000 * median["bare"],
        "overhead_ratio": ratio,
        "target_overhead_ratio": TARGET,
        "meets_target": ratio <= TARGET,
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
