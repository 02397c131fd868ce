"""EC² (Mu et al., CVPR 2023, appendix A): an emergent "language" of demonstration videos, a language
model pre-trained by masked trajectory completion, and the embodied representation a BC head reads.

    video (20 frames, first and last kept) -> frame encoder -> (20, frame_dim)
        speaker:  GPT over the frame embeddings, then one token at a time (Listing 1): the last
                  position's logits / temperature -> straight-through Gumbel-softmax -> a one-hot
                  token, whose embedding is appended; up to `max_tokens` tokens.
        listener: a transformer over the message's token embeddings -> a message vector, scored by
                  cosine against every video of the batch (the other videos are the distractors);
                  cross-entropy on the right one (the referential game).
    trajectory (20 latents of the frame encoder) -> crop a random segment, keep `kept_frames` (10)
        completion LM: [prompt | kept latents at their time steps | one query per cropped step] ->
                  the cropped latents (mean squared error). The prompt is the speaker's message
                  (emergent) or a sentence embedding (natural language).
    downstream: [prompt | current + 9 past latents] -> the LM's last output = m_t, the embodied
                  representation a BC head concatenates with proprioception.

What the appendix leaves open, chosen here and kept as config fields: the vocabulary size, the
listener (the same GPT-like block, reading the tokens bidirectionally), the game's loss (InfoNCE over
in-batch videos, cosine similarity over `listener_temperature`), the completion loss (MSE on the
latents) and that the frame encoder is frozen during completion: its latents are the targets, and a
target the model may move collapses to a constant.

The paper's transformer (8 layers, 16 heads, width 512) has 25.2 M parameters in its blocks; with
the token and position tables of this module the speaker's GPT comes to the appendix's 25.81 M
within a few percent (tested).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from huggingface_hub import PyTorchModelHubMixin, constants
from torch import nn

from ucmr_policy.encoders.backbones import build_trunk
from ucmr_policy.encoders.base import ImageEncoder
from ucmr_policy.encoders.factory import register_encoder
from ucmr_policy.encoders.pretrained import load_pretrained, saved_or_new

PROMPT_KINDS = ("emergent", "language")


@dataclass
class EC2Config:
    backbone: str = "resnet50"  # A.1: "we encode each frame into a 512 dimension vector by ResNet-50"
    image_size: int = 224
    pretrained_path: str | None = None  # optional local ImageNet weights for the frame encoder
    frame_dim: int = 512  # A.1
    video_frames: int = 20  # A.1: input videos are subsampled to 20 frames, first and last kept
    max_tokens: int = 10  # A.1: "the maximum length of emergent language is set as 10"
    vocab_size: int = 64  # not in the appendix: our choice
    layers: int = 8  # A.4
    heads: int = 16  # A.4
    width: int = 512  # A.4
    dropout: float = 0.1
    temperature: float = 1.0  # Listing 1: logits / temperature
    gumbel_tau: float = 1.0  # straight-through Gumbel-softmax temperature
    listener_temperature: float = 0.1  # InfoNCE temperature of the referential game (our choice)
    kept_frames: int = 10  # A.2: the remaining trajectory has length 10; the cropped segment is the rest
    history: int = 10  # A.3: the current state and 9 past states
    language_dim: int = 384  # the sentence encoder's width (all-MiniLM-L6-v2)

    def __post_init__(self) -> None:
        problems = []
        if self.width % self.heads:
            problems.append(f"width {self.width} must be divisible by heads {self.heads}")
        for name in ("frame_dim", "video_frames", "max_tokens", "layers", "heads", "width", "history", "language_dim"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.vocab_size < 2:
            problems.append(f"vocab_size must be >= 2, got {self.vocab_size}")
        if not 0 < self.kept_frames < self.video_frames:
            problems.append(f"kept_frames must be in (0, video_frames={self.video_frames}), got {self.kept_frames}")
        if self.history > self.video_frames:
            problems.append(f"history {self.history} must be <= video_frames {self.video_frames}")
        for name in ("temperature", "gumbel_tau", "listener_temperature"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.dropout < 1:
            problems.append(f"dropout must be in [0, 1), got {self.dropout}")
        if problems:
            raise ValueError("bad EC2 config: " + "; ".join(problems))

    @property
    def max_positions(self) -> int:
        """Longest sequence any of the three models reads (speaker: frames + tokens)."""
        return self.video_frames + self.max_tokens


class GPT(nn.Module):
    """Pre-norm transformer blocks with learned positions; causal unless told otherwise."""

    def __init__(self, width: int, layers: int, heads: int, max_positions: int, dropout: float):
        super().__init__()
        self.position = nn.Parameter(torch.zeros(1, max_positions, width))
        nn.init.normal_(self.position, std=0.02)
        block = nn.TransformerEncoderLayer(
            width, heads, 4 * width, dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.blocks = nn.TransformerEncoder(block, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(width)

    def forward(self, x: torch.Tensor, causal: bool = True, positions: torch.Tensor | None = None) -> torch.Tensor:
        """(B, T, width) -> (B, T, width); `positions` (T,) picks the position rows (default 0..T-1)."""
        t = x.shape[1]
        if t > self.position.shape[1]:
            raise ValueError(f"sequence of {t} is longer than the {self.position.shape[1]} positions")
        pos = self.position[:, :t] if positions is None else self.position[:, positions]
        mask = nn.Transformer.generate_square_subsequent_mask(t, device=x.device) if causal else None
        return self.norm(self.blocks(x + pos, mask=mask, is_causal=causal))


class FrameEncoder(ImageEncoder):
    """ResNet trunk -> Linear -> frame_dim: the per-frame embedding every EC² stage reads."""

    def __init__(self, config: EC2Config):
        super().__init__()
        trunk = build_trunk(config.backbone, config.pretrained_path)
        self.backbone, self._cam_name = trunk.net, trunk.cam_layer
        self.head = nn.Linear(trunk.pool_dim, config.frame_dim)
        self.feature_dim, self.image_size = config.frame_dim, config.image_size

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(x))

    def gradcam_layer(self) -> nn.Module:
        return self.backbone.get_submodule(self._cam_name)


@dataclass
class Message:
    """A batch of emergent messages: one-hot tokens (carrying the straight-through gradient) and ids."""

    onehot: torch.Tensor  # (B, max_tokens, vocab_size)
    ids: torch.Tensor  # (B, max_tokens) int64


class Speaker(nn.Module):
    def __init__(self, config: EC2Config):
        super().__init__()
        self.config = config
        self.frames_in = nn.Linear(config.frame_dim, config.width)
        self.token_embedding = nn.Linear(config.vocab_size, config.width, bias=False)  # one-hot @ E
        self.gpt = GPT(config.width, config.layers, config.heads, config.max_positions, config.dropout)
        self.lm_head = nn.Linear(config.width, config.vocab_size)

    def forward(self, frames: torch.Tensor, sample: bool = True) -> Message:
        """(B, F, frame_dim) frame embeddings -> a message, token by token (Listing 1).

        `sample`: Gumbel noise (training); otherwise the argmax token (a deterministic message).
        Both pass the gradient straight through the softmax.
        """
        c = self.config
        x = self.frames_in(frames)
        tokens = []
        for _ in range(c.max_tokens):
            logits = self.lm_head(self.gpt(x)[:, -1]) / c.temperature
            if sample:
                y = F.gumbel_softmax(logits, tau=c.gumbel_tau, hard=True)
            else:
                soft = logits.softmax(-1)
                y = F.one_hot(soft.argmax(-1), c.vocab_size).to(soft) - soft.detach() + soft
            tokens.append(y)
            x = torch.cat((x, self.token_embedding(y)[:, None]), dim=1)
        onehot = torch.stack(tokens, dim=1)
        return Message(onehot, onehot.argmax(-1))


class Listener(nn.Module):
    """Reads a message and the candidate videos into one space; the game's score is their cosine."""

    def __init__(self, config: EC2Config):
        super().__init__()
        self.config = config
        self.token_embedding = nn.Linear(config.vocab_size, config.width, bias=False)
        self.gpt = GPT(config.width, config.layers, config.heads, config.max_tokens, config.dropout)
        self.message_out = nn.Linear(config.width, config.width)
        self.video_out = nn.Sequential(
            nn.Linear(config.frame_dim, config.width), nn.GELU(), nn.Linear(config.width, config.width)
        )

    def scores(self, message: Message, frames: torch.Tensor) -> torch.Tensor:
        """(B_messages, B_videos) cosine similarities over the listener temperature."""
        m = self.message_out(self.gpt(self.token_embedding(message.onehot), causal=False).mean(dim=1))
        v = self.video_out(frames.mean(dim=1))
        return F.normalize(m, dim=-1) @ F.normalize(v, dim=-1).T / self.config.listener_temperature


class CompletionLM(nn.Module):
    """The language model of masked trajectory completion (A.2) and of the embodied representation (A.3)."""

    def __init__(self, config: EC2Config):
        super().__init__()
        self.config = config
        w = config.width
        self.emergent_in = nn.Linear(config.vocab_size, w, bias=False)
        self.language_in = nn.Linear(config.language_dim, w)
        self.latent_in = nn.Linear(config.frame_dim, w)
        self.time = nn.Embedding(config.video_frames, w)  # a latent's (or query's) step in the trajectory
        self.kind = nn.Embedding(3, w)  # prompt, latent, query
        self.query = nn.Parameter(torch.zeros(1, 1, w))
        self.gpt = GPT(w, config.layers, config.heads, config.max_tokens + 2 * config.video_frames, config.dropout)
        self.latent_out = nn.Linear(w, config.frame_dim)

    def prompt_tokens(self, prompt: Message | torch.Tensor, kind: str) -> torch.Tensor:
        """(B, P, width): an emergent message's tokens, or one token for a (B, language_dim) sentence."""
        if kind not in PROMPT_KINDS:
            raise ValueError(f"prompt kind must be one of {PROMPT_KINDS}, got {kind!r}")
        if kind == "emergent":
            if not isinstance(prompt, Message):
                raise TypeError("an emergent prompt is a speaker Message")
            x = self.emergent_in(prompt.onehot)
        else:
            if not torch.is_tensor(prompt) or prompt.ndim != 2 or prompt.shape[1] != self.config.language_dim:
                shape = tuple(prompt.shape) if torch.is_tensor(prompt) else type(prompt).__name__
                want = f"(B, {self.config.language_dim})"
                raise ValueError(f"a language prompt is a {want} sentence embedding, got {shape}")
            x = self.language_in(prompt)[:, None]
        return x + self.kind.weight[0]

    def _run(self, prompt, kind, latents, steps, query_steps=None) -> torch.Tensor:
        parts = [self.prompt_tokens(prompt, kind), self.latent_in(latents) + self.time(steps) + self.kind.weight[1]]
        if query_steps is not None:
            q = self.query + self.time(query_steps) + self.kind.weight[2]
            parts.append(q.expand(len(latents), -1, -1))
        return self.gpt(torch.cat(parts, dim=1))

    def complete(self, prompt, kind: str, kept: torch.Tensor, kept_steps: torch.Tensor, cropped_steps: torch.Tensor):
        """Predicted latents (B, n_cropped, frame_dim) at `cropped_steps` from the kept ones (B, n_kept, frame_dim)."""
        out = self._run(prompt, kind, kept, kept_steps, cropped_steps)
        return self.latent_out(out[:, -len(cropped_steps) :])

    def represent(self, prompt, kind: str, history: torch.Tensor) -> torch.Tensor:
        """m_t (B, width): the output at the current state of (B, history, frame_dim), oldest first."""
        steps = torch.arange(history.shape[1], device=history.device)
        return self._run(prompt, kind, history, steps)[:, -1]


def crop_segment(n_frames: int, kept: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(kept steps, cropped steps): one random contiguous segment of n_frames - kept steps is cropped."""
    cut = n_frames - kept
    start = int(rng.integers(0, n_frames - cut + 1))
    cropped = np.arange(start, start + cut)
    return np.setdiff1d(np.arange(n_frames), cropped), cropped


class EC2Model(nn.Module, PyTorchModelHubMixin, library_name="ucmr_policy", tags=["ec2", "image-encoder"]):
    """Frame encoder, speaker, listener and completion LM, with the three stages' losses."""

    def __init__(self, config: EC2Config | None = None):
        super().__init__()
        self.config = config = config or EC2Config()
        self._hub_mixin_config = config
        self.frame_encoder = FrameEncoder(config)
        self.speaker = Speaker(config)
        self.listener = Listener(config)
        self.lm = CompletionLM(config)

    def encode_video(self, videos: torch.Tensor) -> torch.Tensor:
        """(B, F, 3, H, W) frames (uint8 or [0, 1] floats) -> (B, F, frame_dim)."""
        b, f = videos.shape[:2]
        return self.frame_encoder(videos.flatten(0, 1)).view(b, f, -1)

    def referential_loss(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(loss, accuracy) of the game on (B, F, frame_dim): each video's message must pick it out."""
        if frames.shape[1] != self.config.video_frames:
            raise ValueError(f"the speaker reads {self.config.video_frames}-frame videos, got {frames.shape[1]}")
        logits = self.listener.scores(self.speaker(frames), frames)
        target = torch.arange(len(frames), device=frames.device)
        return F.cross_entropy(logits, target), (logits.argmax(-1) == target).float().mean()

    def message(self, frames: torch.Tensor) -> Message:
        """The speaker's deterministic message for (B, F, frame_dim) videos, with no gradient."""
        with torch.no_grad():
            m = self.speaker(frames, sample=False)
        return Message(m.onehot.detach(), m.ids)

    def completion_loss(self, latents: torch.Tensor, prompt, kind: str, rng: np.random.Generator) -> torch.Tensor:
        """MSE of the cropped segment of (B, video_frames, frame_dim) latents, predicted from the rest."""
        c = self.config
        if latents.shape[1] != c.video_frames:
            raise ValueError(f"completion reads {c.video_frames}-step trajectories, got {latents.shape[1]}")
        steps = crop_segment(c.video_frames, c.kept_frames, rng)
        kept, cropped = (torch.as_tensor(i, device=latents.device) for i in steps)
        target = latents[:, cropped].detach()
        return F.mse_loss(self.lm.complete(prompt, kind, latents[:, kept], kept, cropped), target)

    @classmethod
    def load(cls, path: str | os.PathLike) -> EC2Model:
        """A model saved with `save_pretrained(path)`; a missing directory is a named error."""
        if not os.path.isfile(os.path.join(path, constants.SAFETENSORS_SINGLE_FILE)):
            raise FileNotFoundError(f"no EC2 model at {path} (expected {constants.SAFETENSORS_SINGLE_FILE})")
        return cls.from_pretrained(str(path))

    @classmethod
    def _from_pretrained(cls, *, model_id: str, map_location: str = "cpu", strict: bool = True, config=None, **kwargs):
        return load_pretrained(cls, EC2Config, model_id, config, map_location, strict, **kwargs)


@register_encoder("ec2")
def make_ec2_frame_encoder(path: str | None = None, **config_kwargs) -> FrameEncoder:
    """The frame encoder of a pre-trained EC² model (`path`), or a fresh one from EC2Config fields."""
    return saved_or_new(
        lambda p: EC2Model.load(p).frame_encoder, lambda **kw: FrameEncoder(EC2Config(**kw)), path, config_kwargs
    )
