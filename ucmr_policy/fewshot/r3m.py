"""R3M (Nair et al. 2022) as the EC² appendix §D.2 writes it (Eqs. 2-4), trained on our own videos.

    videos (B, T, 3, H, W) --sample I_0 < I_i < I_j < I_k per video--> trunk --> z_0, z_i, z_j, z_k
    L = λ1·L_tcn + λ2·L_lang + λ3·mean‖z‖₁ + λ4·mean‖z‖₂                                        (Eq. 4)

* L_tcn (Eq. 2): InfoNCE in which the frame nearer in time is the positive; the farther frame of the
  same video and `num_negatives` frames of other videos in the batch are the negatives. Like R3M's
  trainer we use both ends as anchors (i: positive j, negative k; k: positive j, negative i) and
  average the two terms; the other videos' negatives are their frames at the anchor's index.
* L_lang (Eq. 3): a score model G(z_0, z_t, l), an MLP over the concatenation, must score the later
  frame above the earlier one for the video's own instruction l, and above other videos' (z_0, z_t)
  paired with l. As in R3M's trainer, three (earlier, later) pairs per video: (0, i), (i, j), (j, k).
* Similarity S: the appendix writes -‖a-b‖₂², R3M's code (which trained the released weights) uses
  -‖a-b‖₂. We default to the code's ("l2"): its logits grow linearly, not quadratically, with the
  distance, so InfoNCE does not saturate on 2048-d features. "squared_l2" is the appendix's form.

Our choices where neither the appendix nor R3M says (or where we depart from R3M's code):
* losses are batch means, not the appendix's sums (only the step size differs);
* the other-video negatives never include the video itself (R3M's randperm shuffles can pick it);
* the sparsity terms are averaged over all four sampled frames (Eq. 4 writes F(I_i));
* the clip: its start lies in the first `clip_margin` of the video and its end in the last, as in
  R3M's loader; I_0 is the clip's first frame and i < j < k are drawn inside the clip (j uniform,
  then i and k uniform on each side), so a video needs >= 4 frames;
* augmentation (`augment`, training mode only) is R3M's "rctraj": one RandomResizedCrop box per clip,
  shared by its frames; the box is clamped to the image instead of torchvision's 10 retries;
* the language embedding is an input tensor of `lang_dim` (our sentence encoder: 384-d MiniLM;
  R3M used frozen 768-d DistilBERT); clips without an instruction are masked out of L_lang.

`R3MEncoder` holds the trunk (what `encode` returns: the pooled ResNet features, no head, like R3M's
fc=Identity) and G. R3M's ResNet is trained from scratch (its code builds it with pretrained=False); a
local state dict (R3M's release, keys "module.convnet.*", or a torchvision ResNet) can initialise the
trunk through `pretrained_path`. Inputs go through `ImageEncoder.forward` like every encoder here
(resized to `image_size`, ImageNet-normalised; R3M's Resize(256)+CenterCrop(224) is the caller's).
`train_r3m` is a small resumable loop over a video tensor.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from ucmr_policy.encoders.backbones import build_trunk, load_local_state_dict, weights_from_checkpoint
from ucmr_policy.encoders.base import ImageEncoder
from ucmr_policy.encoders.checkpoint import ResumableTrainConfig, tensor_fingerprint, train_resumable
from ucmr_policy.encoders.factory import register_encoder
from ucmr_policy.encoders.pretrained import load_pretrained, saved_or_new

logger = logging.getLogger(__name__)
BACKBONES = ("resnet18", "resnet34", "resnet50", "resnet_small")
SIMILARITIES = ("l2", "squared_l2", "cosine")
FRAMES_PER_SAMPLE = 4  # I_0, I_i, I_j, I_k


@dataclass
class R3MConfig:
    backbone: str = "resnet50"  # appendix D.2 (ResNet-50); "resnet_small" at CPU scale
    image_size: int = 224  # R3M's eval transform ends in CenterCrop(224)
    lang_dim: int = 384  # sentence-embedding size (all-MiniLM-L6-v2); R3M: 768 (DistilBERT)
    lang_hidden: int = 1024  # G = MLP [2D + lang_dim -> 1024 x 4 -> 1], R3M's language reward head
    lang_layers: int = 4
    tcn_weight: float = 1.0  # λ1
    lang_weight: float = 1.0  # λ2 (the released model; R3M's config default is 0)
    l1_weight: float = 1e-5  # λ3
    l2_weight: float = 1e-5  # λ4
    num_negatives: int = 3  # other-video frames per InfoNCE term (R3M's num_neg_v)
    similarity: str = "l2"  # see the module docstring
    clip_margin: float = 0.2  # α of R3M's loader
    augment: bool = True
    crop_scale: tuple[float, float] = (0.2, 1.0)  # R3M's RandomResizedCrop scale
    pretrained_path: str | None = None  # local state dict for the trunk at init (R3M release or torchvision)

    def __post_init__(self):
        self.crop_scale = tuple(self.crop_scale)  # config.json stores it as a list
        problems = []
        if self.backbone not in BACKBONES:
            problems.append(f"backbone must be one of {BACKBONES}, got {self.backbone!r}")
        if self.similarity not in SIMILARITIES:
            problems.append(f"similarity must be one of {SIMILARITIES}, got {self.similarity!r}")
        for name in ("image_size", "lang_dim", "lang_hidden", "num_negatives"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.lang_layers < 0:
            problems.append(f"lang_layers must be >= 0, got {self.lang_layers}")
        for name in ("tcn_weight", "lang_weight", "l1_weight", "l2_weight"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.clip_margin < 0.5:
            problems.append(f"clip_margin must be in [0, 0.5), got {self.clip_margin}")
        lo, hi = self.crop_scale if len(self.crop_scale) == 2 else (0.0, -1.0)
        if not 0.0 < lo <= hi <= 1.0:
            problems.append(f"crop_scale must be (low, high) with 0 < low <= high <= 1, got {self.crop_scale}")
        if problems:
            raise ValueError("invalid R3M config: " + "; ".join(problems))


# ------------------------------------------------------------------------------------------ losses
def similarity(a: torch.Tensor, b: torch.Tensor, kind: str = "l2") -> torch.Tensor:
    """S(a, b) over the last dim: -‖a-b‖₂ ("l2", R3M's code), -‖a-b‖₂² ("squared_l2", the appendix), cosine."""
    if kind == "l2":
        return -torch.linalg.vector_norm(a - b, dim=-1)
    if kind == "squared_l2":
        return -(a - b).pow(2).sum(-1)
    if kind == "cosine":
        return F.cosine_similarity(a, b, dim=-1)
    raise ValueError(f"similarity must be one of {SIMILARITIES}, got {kind!r}")


def time_contrastive_loss(
    z_i: torch.Tensor, z_j: torch.Tensor, z_k: torch.Tensor, negatives: torch.Tensor, kind: str = "l2"
) -> torch.Tensor:
    """Eq. 2, batch mean of -log e^S(i,j) / (e^S(i,j) + e^S(i,k) + Σ_n e^S(i,neg_n)).

    z_i (anchor), z_j (temporally closer: the positive), z_k (farther, same video): (B, D);
    negatives: (B, N, D) frames of other videos.
    """
    logits = torch.cat(
        [
            similarity(z_i, z_j, kind)[:, None],
            similarity(z_i, z_k, kind)[:, None],
            similarity(z_i[:, None], negatives, kind),
        ],
        dim=1,
    )
    return -logits.log_softmax(dim=1)[:, 0].mean()


class LanguageScore(nn.Module):
    """G(z_0, z_t, l): does going from frame 0 to frame t complete instruction l? MLP over the concat, no sigmoid."""

    def __init__(self, feature_dim: int, lang_dim: int, hidden: int = 1024, layers: int = 4):
        super().__init__()
        dims = [2 * feature_dim + lang_dim] + [hidden] * layers
        mods: list[nn.Module] = []
        for d_in, d_out in zip(dims[:-1], dims[1:]):
            mods += [nn.Linear(d_in, d_out), nn.ReLU(inplace=True)]
        mods.append(nn.Linear(dims[-1], 1))
        self.net = nn.Sequential(*mods)

    def forward(self, z_0: torch.Tensor, z_t: torch.Tensor, lang: torch.Tensor) -> torch.Tensor:
        """(..., D), (..., D), (..., L) -> (...) scores."""
        return self.net(torch.cat([z_0, z_t, lang], dim=-1)).squeeze(-1)


def language_alignment_loss(
    score: nn.Module,
    z_0: torch.Tensor,
    z_early: torch.Tensor,
    z_late: torch.Tensor,
    lang: torch.Tensor,
    neg_z_0: torch.Tensor,
    neg_z_t: torch.Tensor,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Eq. 3: InfoNCE with positive G(z_0, z_late, l), hard negative G(z_0, z_early, l) and other
    videos' G(neg_z_0, neg_z_t, l) (the instruction stays this video's).

    z_*: (B, D), lang: (B, L), neg_*: (B, N, D); mask (B,) bool keeps the videos that have an instruction.
    """
    pos = score(z_0, z_late, lang)[:, None]
    hard = score(z_0, z_early, lang)[:, None]
    neg = score(neg_z_0, neg_z_t, lang[:, None].expand(-1, neg_z_t.shape[1], -1))
    per_video = -torch.cat([pos, hard, neg], dim=1).log_softmax(dim=1)[:, 0]
    if mask is None:
        return per_video.mean()
    mask = mask.to(per_video.dtype)
    return (per_video * mask).sum() / mask.sum().clamp(min=1.0)


def sparsity_penalty(z: torch.Tensor, l1_weight: float = 1.0, l2_weight: float = 1.0) -> torch.Tensor:
    """l1_weight · mean ‖z‖₁ + l2_weight · mean ‖z‖₂ (norms over the last dim, not squared; R3M's code)."""
    return l1_weight * z.abs().sum(-1).mean() + l2_weight * torch.linalg.vector_norm(z, dim=-1).mean()


# ---------------------------------------------------------------------------------------- sampling
def _randint(low: torch.Tensor, high: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """Uniform integers in [low, high] (inclusive), elementwise."""
    u = torch.rand(low.shape, generator=generator)
    return torch.minimum(low + (u * (high - low + 1)).long(), high)


def sample_frame_indices(
    batch_size: int, num_frames: int, generator: torch.Generator | None = None, clip_margin: float = 0.2
) -> torch.Tensor:
    """(B, 4) frame indices (0, i, j, k) per video with clip_start = I_0 < i < j < k <= clip_end < T."""
    if num_frames < FRAMES_PER_SAMPLE:
        raise ValueError(
            f"R3M samples 4 ordered frames (I_0 < I_i < I_j < I_k) per video; "
            f"a video of {num_frames} frames is too short"
        )
    margin = min(int(clip_margin * num_frames), (num_frames - FRAMES_PER_SAMPLE) // 2)
    full = lambda v: torch.full((batch_size,), v, dtype=torch.long)
    start = _randint(full(0), full(margin), generator)
    end = _randint(full(num_frames - 1 - margin), full(num_frames - 1), generator)
    j = _randint(start + 2, end - 1, generator)
    i = _randint(start + 1, j - 1, generator)
    k = _randint(j + 1, end, generator)
    return torch.stack([start, i, j, k], dim=1)


def other_video_indices(batch_size: int, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """(B, n) indices of n distinct other videos of the batch for each video (never itself)."""
    if n > batch_size - 1:
        raise ValueError(f"{n} negatives from other videos need a batch of >= {n + 1} videos, got {batch_size}")
    keys = torch.rand(batch_size, batch_size, generator=generator)
    keys.fill_diagonal_(2.0)  # sorts itself last
    return keys.argsort(dim=1)[:, :n]


def clip_random_resized_crop(
    frames: torch.Tensor, size: int, scale: tuple[float, float], generator: torch.Generator | None = None
) -> torch.Tensor:
    """(B, F, 3, H, W) float in [0, 1] -> (B, F, 3, size, size): one random box per clip (R3M's "rctraj")."""
    _, _, _, h_img, w_img = frames.shape
    out = []
    for clip in frames:
        u = torch.rand(4, generator=generator).tolist()
        area = h_img * w_img * (scale[0] + u[0] * (scale[1] - scale[0]))
        ratio = math.exp(math.log(3 / 4) + u[1] * math.log(16 / 9))
        w = min(w_img, max(1, round(math.sqrt(area * ratio))))
        h = min(h_img, max(1, round(math.sqrt(area / ratio))))
        top, left = int(u[2] * (h_img - h + 1)), int(u[3] * (w_img - w + 1))
        box = clip[:, :, top : top + h, left : left + w]
        out.append(F.interpolate(box, size=(size, size), mode="bilinear", align_corners=False, antialias=True))
    return torch.stack(out)


# ------------------------------------------------------------------------------------------- model
def _trunk_state_from_file(path: str | Path) -> dict[str, torch.Tensor]:
    """A state dict from R3M's release ({"r3m": {"module.convnet.*": ...}}), a flat dump of it, or torchvision,
    renamed to the keys of `backbones.build_trunk` (conv1/bn1 -> stem.0/stem.1, no fc)."""
    raw = load_local_state_dict(path)
    if isinstance(raw.get("r3m"), dict):
        raw = raw["r3m"]
    state = {k.removeprefix("module."): v for k, v in raw.items() if torch.is_tensor(v)}
    if any(k.startswith("convnet.") for k in state):  # R3M: keep the ResNet, drop the language modules
        state = {k.removeprefix("convnet."): v for k, v in state.items() if k.startswith("convnet.")}
    renamed = {}
    for key, value in state.items():
        if key.startswith("fc."):
            continue
        for old, new in (("conv1.", "stem.0."), ("bn1.", "stem.1.")):
            if key.startswith(old):
                key = new + key.removeprefix(old)
        renamed[key] = value
    return renamed


def load_trunk_weights(trunk: nn.Module, path: str | Path, backbone: str) -> None:
    """Load a local state dict into `trunk`; one ValueError naming missing, unexpected and mis-shaped keys."""
    state, expected = _trunk_state_from_file(path), trunk.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    shapes = [
        f"{k} {tuple(state[k].shape)} != {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and state[k].shape != v.shape
    ]
    if missing or unexpected or shapes:
        found = {"missing": missing, "unexpected": unexpected, "wrong shape": shapes}
        parts = [f"{name} ({len(keys)}): {keys[:5]}" for name, keys in found.items() if keys]
        raise ValueError(f"{path} does not fit the R3M {backbone} trunk: " + "; ".join(parts))
    trunk.load_state_dict(state, strict=True)
    logger.info("loaded R3M %s trunk weights from %s", backbone, path)


class R3MEncoder(ImageEncoder, PyTorchModelHubMixin, library_name="ucmr_policy", tags=["r3m", "image-encoder"]):
    """Trunk (the features) + language score G (training only). `save_pretrained` / `from_pretrained` as UCMR."""

    def __init__(self, config: R3MConfig | None = None):
        super().__init__()
        self.config = config = config or R3MConfig()
        self._hub_mixin_config = config  # so save_pretrained writes config.json even for R3MEncoder()
        with weights_from_checkpoint():  # R3M trains from scratch: no "no ImageNet weights" warning
            trunk = build_trunk(config.backbone)
        self.trunk, self._cam_name = trunk.net, trunk.cam_layer
        self.feature_dim, self.image_size = trunk.pool_dim, config.image_size
        self.lang_score = LanguageScore(trunk.pool_dim, config.lang_dim, config.lang_hidden, config.lang_layers)
        if config.pretrained_path:
            load_trunk_weights(self.trunk, config.pretrained_path, config.backbone)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk(x)

    def gradcam_layer(self) -> nn.Module:
        return self.trunk.get_submodule(self._cam_name)

    @classmethod
    def _from_pretrained(cls, *, model_id: str, map_location: str = "cpu", strict: bool = True, config=None, **kwargs):
        return load_pretrained(cls, R3MConfig, model_id, config, map_location, strict, **kwargs)


@register_encoder("r3m")
def make_r3m_encoder(path: str | None = None, **config_kwargs) -> R3MEncoder:
    """A saved R3M from a local dir / Hub repo id (`path`), or a fresh one from R3MConfig fields."""
    return saved_or_new(R3MEncoder.from_pretrained, lambda **kw: R3MEncoder(R3MConfig(**kw)), path, config_kwargs)


# -------------------------------------------------------------------------------------- full loss
def r3m_loss(
    model: R3MEncoder,
    videos: torch.Tensor,
    lang: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
    lang_mask: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """Eq. 4 on a batch of videos (B, T, 3, H, W) (uint8, or float in [0, 1]) with optional instruction
    embeddings lang (B, lang_dim). Returns {"loss", "tcn", "lang", "l1", "l2", "tcn_acc"}; "l1"/"l2" unweighted.
    The frame indices, negatives and crops come from `generator` (CPU)."""
    cfg = model.config
    if videos.ndim != 5 or videos.shape[2] != 3:
        raise ValueError(f"expected videos (B, T, 3, H, W), got shape {tuple(videos.shape)}")
    n_videos, n_frames = videos.shape[:2]
    idx = sample_frame_indices(n_videos, n_frames, generator, cfg.clip_margin)
    other = other_video_indices(n_videos, cfg.num_negatives, generator)
    frames = videos[torch.arange(n_videos, device=videos.device)[:, None], idx.to(videos.device)]  # (B, 4, 3, H, W)
    if cfg.augment and model.training:
        frames = frames.float() / 255.0 if frames.dtype == torch.uint8 else frames.float()
        frames = clip_random_resized_crop(frames, model.image_size, cfg.crop_scale, generator)
    z = model(frames.flatten(0, 1)).view(n_videos, FRAMES_PER_SAMPLE, -1)
    z_0, z_i, z_j, z_k = z.unbind(1)
    other = other.to(z.device)

    tcn = 0.5 * (
        time_contrastive_loss(z_i, z_j, z_k, z_i[other], cfg.similarity)
        + time_contrastive_loss(z_k, z_j, z_i, z_k[other], cfg.similarity)
    )
    with torch.no_grad():  # how often the nearer frame is the more similar one (a progress signal)
        tcn_acc = (similarity(z_i, z_j, cfg.similarity) > similarity(z_i, z_k, cfg.similarity)).float().mean()
    lang_loss = z.new_zeros(())
    if lang is not None and cfg.lang_weight > 0:
        lang = lang.to(z.device, z.dtype)
        terms = [
            language_alignment_loss(model.lang_score, z_0, early, late, lang, z_0[other], late[other], lang_mask)
            for early, late in ((z_0, z_i), (z_i, z_j), (z_j, z_k))
        ]
        lang_loss = torch.stack(terms).mean()
    l1, l2 = sparsity_penalty(z, 1.0, 0.0), sparsity_penalty(z, 0.0, 1.0)
    loss = cfg.tcn_weight * tcn + cfg.lang_weight * lang_loss + cfg.l1_weight * l1 + cfg.l2_weight * l2
    return {"loss": loss, "tcn": tcn, "lang": lang_loss, "l1": l1, "l2": l2, "tcn_acc": tcn_acc}


# ------------------------------------------------------------------------------------------ training
RESUME_KEYS = ("model", "batch_size", "lr", "seed")  # what a resumed run must share with its checkpoint


@dataclass
class R3MTrainConfig(ResumableTrainConfig):
    model: R3MConfig = field(default_factory=R3MConfig)
    steps: int = 1_500_000  # appendix D.2: 1.5 M steps
    batch_size: int = 16  # R3M README's release command
    lr: float = 1e-4  # appendix D.2 (Adam)
    output_dir: str = "outputs/r3m"

    def __post_init__(self):
        problems = self.problems()
        if self.batch_size < self.model.num_negatives + 1:
            n_neg = self.model.num_negatives
            problems.append(f"batch_size {self.batch_size} leaves fewer than num_negatives={n_neg} other videos")
        if problems:
            raise ValueError("invalid R3M training config: " + "; ".join(problems))


def train_r3m(
    cfg: R3MTrainConfig, videos: torch.Tensor, lang: torch.Tensor | None = None, device: str | torch.device = "cpu"
) -> tuple[R3MEncoder, list[dict]]:
    """Train R3M on videos (N, T, 3, H, W) uint8 [+ instruction embeddings (N, lang_dim)]; resumable.

    Step s draws its batch, frames, negatives and crops from a generator seeded by (seed, s), so a run
    resumed from a checkpoint reproduces the uninterrupted one. Writes checkpoints (train_resumable) and
    at the end `output_dir/encoder` (save_pretrained). Returns (model, history rows of mean losses)."""
    if videos.ndim != 5 or len(videos) < cfg.batch_size:
        raise ValueError(f"need videos (N >= batch_size={cfg.batch_size}, T, 3, H, W), got {tuple(videos.shape)}")
    if lang is not None and lang.shape != (len(videos), cfg.model.lang_dim):
        raise ValueError(f"lang must be ({len(videos)}, {cfg.model.lang_dim}), got {tuple(lang.shape)}")
    sample_frame_indices(1, videos.shape[1])  # too-short videos fail here, before any training
    out, fingerprint = Path(cfg.output_dir), tensor_fingerprint(videos, lang)
    torch.manual_seed(cfg.seed)
    model = R3MEncoder(cfg.model).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)

    def step_loss(step: int) -> dict[str, torch.Tensor]:
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step)
        batch = torch.randperm(len(videos), generator=gen)[: cfg.batch_size]
        return r3m_loss(model, videos[batch].to(device), None if lang is None else lang[batch], gen)

    history = train_resumable(model, optimizer, cfg, step_loss, keys=RESUME_KEYS, fingerprint=fingerprint, desc="r3m")
    model.save_pretrained(out / "encoder")
    return model, history
