"""Pre-training EC² on unlabeled videos: the referential game, then masked trajectory completion.

    stage "game"        frame encoder + speaker + listener, on 20-frame subsamples of whole videos
                        (first and last frames kept), the other videos of the batch as distractors;
    stage "completion"  the completion LM on 20-step latent trajectories of the (now frozen) frame
                        encoder, prompted by the speaker's argmax message of the same video, or by
                        the sentence embedding of its instruction (`prompt` = "emergent" | "language";
                        "both" alternates step by step, so one LM serves both kinds of instruction).

Videos come in as a list of (T, 3, H, W) uint8 tensors, one per episode, T >= 20 (a shorter video
is a named error). Each stage resumes from `<output_dir>/checkpoints/last` (safetensors: model,
optimizer, progress) after a kill; the finished model is `<output_dir>/model` (`EC2Model.load`).
Hyperparameters the appendix does not give (learning rates, steps, batch sizes) are ours: Adam
1e-3 with gradient clipping at 1.0 for the game follows ec-nl, the closest public emergent-language
video game (see the notes); completion uses Adam 1e-4.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ucmr_policy.encoders.checkpoint import CheckpointManager
from ucmr_policy.encoders.clips import subsample_keep_ends
from ucmr_policy.fewshot.ec2 import PROMPT_KINDS, EC2Config, EC2Model


@dataclass
class StageConfig:
    steps: int = 1000
    batch_size: int = 32
    lr: float = 1e-3
    grad_clip: float = 1.0
    checkpoint_every: int = 100


@dataclass
class EC2TrainConfig:
    model: EC2Config = field(default_factory=EC2Config)
    game: StageConfig = field(default_factory=StageConfig)
    completion: StageConfig = field(default_factory=lambda: StageConfig(lr=1e-4))
    prompt: str = "emergent"  # what prompts the completion LM: "emergent" | "language" | "both"
    seed: int = 0
    output_dir: str = "outputs/ec2"
    progress: bool = True

    def __post_init__(self) -> None:
        problems = []
        if self.prompt not in (*PROMPT_KINDS, "both"):
            problems.append(f"prompt must be one of {(*PROMPT_KINDS, 'both')}, got {self.prompt!r}")
        for name in ("game", "completion"):
            s = getattr(self, name)
            if s.steps < 0 or s.batch_size < 2 or not s.lr > 0 or s.checkpoint_every < 1:
                problems.append(f"{name}: need steps >= 0, batch_size >= 2, lr > 0, checkpoint_every >= 1, got {s}")
        if problems:
            raise ValueError("bad EC2 training config: " + "; ".join(problems))


def check_videos(videos: list[torch.Tensor], frames: int) -> None:
    short = [(i, len(v)) for i, v in enumerate(videos) if len(v) < frames]
    if short:
        raise ValueError(f"videos shorter than the {frames}-frame window (index, frames): {short[:5]}")
    if len(videos) < 2:
        raise ValueError(f"the referential game needs at least 2 videos, got {len(videos)}")


def sample_clips(videos: list[torch.Tensor], batch: int, frames: int, rng: np.random.Generator) -> tuple:
    """(B, frames, 3, H, W) subsampled clips of `batch` distinct videos, and their indices."""
    which = rng.choice(len(videos), size=min(batch, len(videos)), replace=False)
    clips = [videos[i][torch.as_tensor(subsample_keep_ends(len(videos[i]), frames, rng))] for i in which]
    return torch.stack(clips), which


class EC2Trainer:
    def __init__(self, cfg: EC2TrainConfig, videos: list[torch.Tensor], sentences: torch.Tensor | None = None):
        """`sentences`: (n_videos, language_dim) instruction embeddings, needed for prompt="language"."""
        check_videos(videos, cfg.model.video_frames)
        if cfg.prompt != "emergent" and (sentences is None or len(sentences) != len(videos)):
            raise ValueError(f"prompt={cfg.prompt!r} needs one sentence embedding per video")
        self.cfg, self.videos, self.sentences = cfg, videos, sentences
        torch.manual_seed(cfg.seed)
        self.model = EC2Model(cfg.model)
        self.out = Path(cfg.output_dir)
        self.ckpt = CheckpointManager(self.out)

    def _optimizer(self, stage: str) -> torch.optim.Optimizer:
        if stage == "game":
            params = [*self.model.frame_encoder.parameters(), *self.model.speaker.parameters(),
                      *self.model.listener.parameters()]  # fmt: skip
        else:
            params = list(self.model.lm.parameters())
        return torch.optim.Adam(params, lr=getattr(self.cfg, stage).lr)

    def _resume(self, stage: str, opt) -> int:
        """Steps already done in `stage` (loads the checkpoint into the model and optimizer)."""
        found = self.ckpt.find()
        if found is None:
            return 0
        state = self.ckpt.load_state(found)
        order = ("game", "completion")
        self.ckpt.load_model(found, self.model)
        if state["stage"] == stage:
            self.ckpt.load_optimizer(found, opt)
            return int(state["steps"])
        return getattr(self.cfg, stage).steps if order.index(state["stage"]) > order.index(stage) else 0

    def _step(self, stage: str, rng: np.random.Generator, step: int = 0) -> dict:
        m, c = self.model, self.cfg.model
        clips, which = sample_clips(self.videos, getattr(self.cfg, stage).batch_size, c.video_frames, rng)
        if stage == "game":
            loss, accuracy = m.referential_loss(m.encode_video(clips))
            return {"loss": loss, "accuracy": accuracy.item()}
        with torch.no_grad():
            latents = m.encode_video(clips)
        kind = self.cfg.prompt if self.cfg.prompt != "both" else PROMPT_KINDS[step % 2]
        prompt = m.message(latents) if kind == "emergent" else self.sentences[torch.as_tensor(which)]
        return {"loss": m.completion_loss(latents, prompt, kind, rng)}

    def run_stage(self, stage: str) -> list[dict]:
        s = getattr(self.cfg, stage)
        opt = self._optimizer(stage)
        done = self._resume(stage, opt)
        self.model.train()
        if stage == "completion":
            self.model.frame_encoder.eval()  # frozen: its latents are the targets
        history = []
        bar = tqdm(range(done, s.steps), f"ec2 {stage}", initial=done, total=s.steps, disable=not self.cfg.progress)
        for step in bar:
            # every step draws from its own seeds, so a resumed run repeats the uninterrupted one exactly
            torch.manual_seed(self.cfg.seed * 1_000_003 + step * 2 + (stage == "completion"))
            out = self._step(stage, np.random.default_rng([self.cfg.seed, step, stage == "completion"]), step)
            opt.zero_grad(set_to_none=True)
            out["loss"].backward()
            torch.nn.utils.clip_grad_norm_([p for g in opt.param_groups for p in g["params"]], s.grad_clip)
            opt.step()
            row = {"step": step + 1, **{k: float(v.detach() if torch.is_tensor(v) else v) for k, v in out.items()}}
            history.append(row)
            bar.set_postfix(loss=f"{row['loss']:.4f}")
            if (step + 1) % s.checkpoint_every == 0 or step + 1 == s.steps:
                self.ckpt.save(self.model, opt, {"stage": stage, "steps": step + 1, "config": asdict(self.cfg)})
                with (self.out / "history.jsonl").open("a") as f:
                    f.write(json.dumps({"stage": stage, **row}) + "\n")
        return history

    def train(self) -> EC2Model:
        self.out.mkdir(parents=True, exist_ok=True)
        for stage in ("game", "completion"):
            self.run_stage(stage)
        self.model.eval()
        self.model.save_pretrained(self.out / "model")
        return self.model


def game_report(scores: torch.Tensor, message_ids: torch.Tensor, groups: list) -> dict:
    """What a referential game over n videos shows, from the listener's (n, n) `scores` (message i
    against video j), the speaker's (n, max_tokens) `message_ids` and each video's group (its task).

    `video_accuracy`: message i picks video i (chance 1 / n); `group_accuracy`: it picks a video of
    i's group; `group_only_accuracy`: the video accuracy of a listener that tells groups apart and
    guesses within one, what messages naming the task alone would score; `distinct_messages`: how
    many different token sequences the n videos get.
    """
    n = len(groups)
    if scores.shape != (n, n) or len(message_ids) != n:
        raise ValueError(f"{n} groups need ({n}, {n}) scores and {n} messages, got {tuple(scores.shape)}, "
                         f"{len(message_ids)}")  # fmt: skip
    pick = scores.argmax(-1).tolist()
    sizes = {g: groups.count(g) for g in groups}
    return {
        "videos": n,
        "groups": len(sizes),
        "video_accuracy": float(np.mean([p == i for i, p in enumerate(pick)])),
        "group_accuracy": float(np.mean([groups[p] == groups[i] for i, p in enumerate(pick)])),
        "group_only_accuracy": float(np.mean([1 / sizes[g] for g in groups])),
        "distinct_messages": len({tuple(m) for m in message_ids.tolist()}),
    }


@torch.no_grad()
def referential_game_report(model: EC2Model, videos: list[torch.Tensor], groups: list) -> dict:
    """`game_report` of one game over all `videos` at once (each video's evenly spaced frames, the
    speaker's argmax message, eval mode; the model's mode is restored after)."""
    check_videos(videos, model.config.video_frames)
    was_training = model.training
    model.eval()
    try:
        clips = torch.stack(
            [v[torch.as_tensor(subsample_keep_ends(len(v), model.config.video_frames))] for v in videos]
        )
        frames = model.encode_video(clips)
        message = model.message(frames)
        return game_report(model.listener.scores(message, frames), message.ids, list(groups))
    finally:
        model.train(was_training)
