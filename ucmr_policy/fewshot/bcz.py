"""BC-Z (Jang et al. 2021) as the EC² appendix §D.1 writes it: a FiLM-conditioned ResNet policy whose task
embedding z comes from a sentence or from a demo video, plus BC-Z's language-regression loss.

    sentence embedding l --Linear--> z_lang ----------------------------┐ 1 - cos(z_video, z_lang)
    demo video w --20 frames, ends kept--> CNN per frame --> temporal conv, mean --> z_video
    z (video or language) --one Linear per block layer--> (γ, β) of each residual block
    image --FiLM-ResNet--> features --concat proprio--> MLP (256, 256) --> action        BC loss

FiLM (BC-Z's `_apply_film`): in every residual block, after the last conv+BN and before the residual
add and ReLU, x = (1 + γ) · x + β. The generators start at zero, so a fresh model is the plain ResNet.
torchvision's BasicBlock has no place for that, so the ResNet is written here: the same layout and
parameter names as torchvision's resnet18/34 (a local ImageNet state dict loads through
`pretrained_path`), and at CPU scale `resnet_small` with `backbones.build_trunk`'s small layout.

Our choices where the papers do not say (or where the open BC-Z code has no counterpart):
* the language path is a fixed random orthogonal projection lang_dim -> task_dim (frozen unless
  `train_language_projection`): BC-Z regresses onto a *frozen* sentence embedding (512-d USE); ours is
  384-d MiniLM, and an orthogonal map keeps its cosines when task_dim >= lang_dim. A trainable target
  could collapse the regression, so it is frozen and also detached in the loss;
* the video encoder (not in BC-Z's open code): `build_trunk` per frame -> Linear -> Conv1d over time
  (kernel 3) + ReLU -> mean over frames -> Linear;
* both embeddings are L2-normalised (the cosine loss ignores the scale; FiLM then sees unit vectors);
  training adds N(0, task_noise_std²) noise to the conditioning embedding (BC-Z's
  task_embedding_noise_std), after the normalisation;
* one action per step from a plain MLP, not BC-Z's 10 waypoints over per-component heads; the BC loss
  is Huber (BC-Z's; "mse" is R3M's and EC²'s) averaged over action dims;
* the 20-frame subsample: 0 and T-1 plus n-2 distinct interior frames drawn at random (training),
  or evenly spaced (no rng, evaluation);
* `train_bcz` (multi-task pre-training): a step draws `videos_per_batch` demos and conditions each
  one's samples on the video of another demo of the same task; no image augmentation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from ucmr_policy.encoders.backbones import build_trunk, load_local_state_dict, weights_from_checkpoint
from ucmr_policy.encoders.base import ImageEncoder
from ucmr_policy.encoders.checkpoint import ResumableTrainConfig, tensor_fingerprint, train_resumable
from ucmr_policy.encoders.clips import subsample_keep_ends
from ucmr_policy.encoders.factory import register_encoder
from ucmr_policy.encoders.pretrained import load_pretrained, saved_or_new

# block widths, blocks per layer, stem: "imagenet" (7x7/2 conv + 3x3/2 max-pool) or "small" (3x3/1 + 2x2 pool)
LAYOUTS = {
    "resnet18": ((64, 128, 256, 512), (2, 2, 2, 2), "imagenet"),
    "resnet34": ((64, 128, 256, 512), (3, 4, 6, 3), "imagenet"),
    "resnet_small": ((32, 64, 128, 256), (1, 1, 1, 1), "small"),
}
VIDEO_BACKBONES = ("resnet18", "resnet34", "resnet50", "resnet_small")
CONDITIONS = ("video", "language")
BC_LOSSES = ("huber", "mse")
LAYER_NAMES = ("layer1", "layer2", "layer3", "layer4")


@dataclass
class BCZConfig:
    backbone: str = "resnet18"  # BC-Z's resnet_size=18; "resnet_small" at CPU scale
    image_size: int = 200  # BC-Z's language-conditioned gin resizes to 200
    pretrained_path: str | None = None  # optional local torchvision ImageNet state dict for the FiLM trunk
    film_layers: tuple[bool, bool, bool, bool] = (True, True, True, True)  # BC-Z: enabled_block_layers
    task_dim: int = 512  # BC-Z's task embedding (the USE sentence embedding is 512-d)
    lang_dim: int = 384  # input sentence embedding (all-MiniLM-L6-v2)
    train_language_projection: bool = False
    video_backbone: str = "resnet18"  # BC-Z: a ResNet-18-based video encoder
    video_frames: int = 20  # appendix D.1
    video_hidden: int = 256
    condition_on: str = "video"  # which embedding the policy is FiLM-conditioned on in `loss`
    task_noise_std: float = 0.1  # BC-Z's task_embedding_noise_std
    proprio_dim: int = 4  # MetaWorld: hand xyz + gripper
    action_dim: int = 4
    hidden_sizes: tuple[int, ...] = (256, 256)  # BC-Z fc_layers
    bc_loss: str = "huber"
    huber_delta: float = 1.0
    bc_weight: float = 1.0
    lang_regression_weight: float = 1.0

    def __post_init__(self):
        self.film_layers = tuple(bool(b) for b in self.film_layers)  # config.json stores lists
        self.hidden_sizes = tuple(self.hidden_sizes)
        problems = []
        if self.backbone not in LAYOUTS:
            problems.append(f"backbone must be one of {tuple(LAYOUTS)}, got {self.backbone!r}")
        if self.video_backbone not in VIDEO_BACKBONES:
            problems.append(f"video_backbone must be one of {VIDEO_BACKBONES}, got {self.video_backbone!r}")
        if self.pretrained_path and self.backbone == "resnet_small":
            problems.append("resnet_small has no ImageNet weights; leave pretrained_path empty")
        if len(self.film_layers) != 4:
            problems.append(f"film_layers needs one flag per block layer (4), got {len(self.film_layers)}")
        for name in ("image_size", "task_dim", "lang_dim", "video_hidden", "action_dim"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.proprio_dim < 0:
            problems.append(f"proprio_dim must be >= 0, got {self.proprio_dim}")
        if self.video_frames < 2:
            problems.append(f"video_frames must be >= 2 (the first and last frame), got {self.video_frames}")
        if self.condition_on not in CONDITIONS:
            problems.append(f"condition_on must be one of {CONDITIONS}, got {self.condition_on!r}")
        if self.bc_loss not in BC_LOSSES:
            problems.append(f"bc_loss must be one of {BC_LOSSES}, got {self.bc_loss!r}")
        if self.huber_delta <= 0:
            problems.append(f"huber_delta must be > 0, got {self.huber_delta}")
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            problems.append(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        for name in ("task_noise_std", "bc_weight", "lang_regression_weight"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)}")
        if problems:
            raise ValueError("invalid BC-Z config: " + "; ".join(problems))


# ---------------------------------------------------------------------------------- FiLM ResNet
def film(x: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """x = (1 + γ) · x + β, per channel: x (B, C, H, W), γ and β (B, C)."""
    return (1.0 + gamma[:, :, None, None]) * x + beta[:, :, None, None]


class FiLMBlock(nn.Module):
    """torchvision's BasicBlock (same parameter names) with FiLM after bn2, before the residual add and ReLU."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, 1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.downsample = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride, bias=False), nn.BatchNorm2d(out_ch))

    def forward(self, x: torch.Tensor, gamma: torch.Tensor | None = None, beta: torch.Tensor | None = None):
        identity = x if self.downsample is None else self.downsample(x)
        out = self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x)))))
        if gamma is not None:
            out = film(out, gamma, beta)
        return F.relu(out + identity)


class FiLMResNet(nn.Module):
    """ResNet trunk whose blocks are FiLM-modulated by a task embedding; (B, 3, H, W) -> pooled (B, C)."""

    def __init__(self, backbone: str, task_dim: int, film_layers=(True, True, True, True)):
        super().__init__()
        widths, blocks, stem = LAYOUTS[backbone]
        if stem == "imagenet":
            self.conv1 = nn.Conv2d(3, widths[0], 7, 2, padding=3, bias=False)
            self.maxpool = nn.MaxPool2d(3, 2, padding=1)
        else:  # 64-px CPU images: keep the resolution (see backbones._small_resnet)
            self.conv1 = nn.Conv2d(3, widths[0], 3, 1, padding=1, bias=False)
            self.maxpool = nn.MaxPool2d(2)
        self.bn1 = nn.BatchNorm2d(widths[0])
        in_ch = widths[0]
        for i, (name, width, n) in enumerate(zip(LAYER_NAMES, widths, blocks)):
            stride = 1 if i == 0 else 2
            layer = [FiLMBlock(in_ch, width, stride)] + [FiLMBlock(width, width) for _ in range(n - 1)]
            setattr(self, name, nn.Sequential(*layer))
            in_ch = width
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.out_dim = widths[-1]
        for m in self.modules():  # torchvision's ResNet init
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        # one linear generator per block layer: task -> (γ, β) of each of its blocks; zero = identity FiLM
        self.film = nn.ModuleDict()
        for name, width, n, on in zip(LAYER_NAMES, widths, blocks, film_layers):
            if on:
                self.film[name] = nn.Linear(task_dim, n * 2 * width)
                nn.init.zeros_(self.film[name].weight)
                nn.init.zeros_(self.film[name].bias)

    def film_params(self, name: str, task: torch.Tensor) -> torch.Tensor:
        """(B, blocks, 2, width): γ = [..., 0, :], β = [..., 1, :] of every block of layer `name`."""
        layer = getattr(self, name)
        return self.film[name](task).view(len(task), len(layer), 2, -1)

    def forward(self, x: torch.Tensor, task: torch.Tensor | None = None) -> torch.Tensor:
        """task (B, task_dim) or None (no FiLM: the plain ResNet)."""
        x = self.maxpool(F.relu(self.bn1(self.conv1(x))))
        for name in LAYER_NAMES:
            params = self.film_params(name, task) if task is not None and name in self.film else None
            for b, block in enumerate(getattr(self, name)):
                x = block(x) if params is None else block(x, params[:, b, 0], params[:, b, 1])
        return torch.flatten(self.pool(x), 1)


def load_imagenet_weights(trunk: FiLMResNet, path: str) -> None:
    """A local torchvision resnet18/34 state dict into the FiLM trunk (its fc is dropped, FiLM stays zero)."""
    state = {k: v for k, v in load_local_state_dict(path).items() if not k.startswith("fc.")}
    expected = {k: v for k, v in trunk.state_dict().items() if not k.startswith("film.")}
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    shapes = [k for k in expected if k in state and state[k].shape != expected[k].shape]
    if missing or unexpected or shapes:
        raise ValueError(
            f"{path} does not fit the FiLM trunk: missing {missing[:5]}, unexpected {unexpected[:5]}, "
            f"wrong shape {shapes[:5]}"
        )
    trunk.load_state_dict(state, strict=False)


# ---------------------------------------------------------------------------------- task encoders
class VideoTaskEncoder(nn.Module):
    """q(z | w): CNN per frame -> Linear -> temporal Conv1d + ReLU -> mean over frames -> Linear -> z."""

    def __init__(self, backbone: str, hidden: int, task_dim: int):
        super().__init__()
        with weights_from_checkpoint():  # trained from scratch with the policy: no ImageNet warning
            trunk = build_trunk(backbone)
        self.frames = trunk.net
        self.proj = nn.Linear(trunk.pool_dim, hidden)
        self.temporal = nn.Conv1d(hidden, hidden, 3, padding=1)
        self.out = nn.Linear(hidden, task_dim)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """Preprocessed frames (B, T, 3, S, S) -> (B, task_dim)."""
        b, t = frames.shape[:2]
        h = self.proj(self.frames(frames.flatten(0, 1))).view(b, t, -1)
        h = F.relu(self.temporal(h.transpose(1, 2))).mean(dim=2)
        return self.out(h)


def language_regression_loss(z_video: torch.Tensor, z_lang: torch.Tensor) -> torch.Tensor:
    """BC-Z's language regression, mean of 1 - cos(z_video, z_lang); the language side is the target (detached)."""
    return (1.0 - F.cosine_similarity(z_video, z_lang.detach(), dim=-1)).mean()


# ---------------------------------------------------------------------------------- encoder, policy
class BCZEncoder(ImageEncoder, PyTorchModelHubMixin, library_name="ucmr_policy", tags=["bcz", "image-encoder"]):
    """FiLM trunk + the two task encoders. `forward(images, task=None)`: task-conditioned image features."""

    def __init__(self, config: BCZConfig | None = None):
        super().__init__()
        self.config = config = config or BCZConfig()
        self._hub_mixin_config = config
        self.trunk = FiLMResNet(config.backbone, config.task_dim, config.film_layers)
        if config.pretrained_path:
            load_imagenet_weights(self.trunk, config.pretrained_path)
        self.video_encoder = VideoTaskEncoder(config.video_backbone, config.video_hidden, config.task_dim)
        self.language_projection = nn.Linear(config.lang_dim, config.task_dim, bias=False)
        nn.init.orthogonal_(self.language_projection.weight)
        self.language_projection.requires_grad_(config.train_language_projection)
        self.feature_dim, self.image_size = self.trunk.out_dim, config.image_size

    def task_from_language(self, lang: torch.Tensor) -> torch.Tensor:
        """Sentence embeddings (B, lang_dim) -> unit task embeddings (B, task_dim)."""
        if lang.ndim != 2 or lang.shape[1] != self.config.lang_dim:
            raise ValueError(f"expected sentence embeddings (B, {self.config.lang_dim}), got {tuple(lang.shape)}")
        return F.normalize(self.language_projection(lang.to(self._mean.device).float()), dim=-1)

    def task_from_video(
        self, video: torch.Tensor | list[torch.Tensor], rng: np.random.Generator | None = None
    ) -> torch.Tensor:
        """Demo videos (B, T, 3, H, W), uint8 or float [0, 1], T >= video_frames, or a list of B
        (T_b, 3, H, W) videos of different lengths -> unit task embeddings (B, task_dim)."""
        if isinstance(video, (list, tuple)):
            return torch.cat([self.task_from_video(v[None], rng) for v in video])
        if video.ndim != 5 or video.shape[2] != 3:
            raise ValueError(f"expected demo videos (B, T, 3, H, W), got shape {tuple(video.shape)}")
        n = self.config.video_frames
        idx = torch.stack([torch.from_numpy(subsample_keep_ends(video.shape[1], n, rng)) for _ in range(len(video))])
        frames = video[torch.arange(len(video), device=video.device)[:, None], idx.to(video.device)]
        frames = self.preprocess(frames.flatten(0, 1)).view(len(video), n, 3, self.image_size, self.image_size)
        return F.normalize(self.video_encoder(frames), dim=-1)

    def encode(self, x: torch.Tensor, task: torch.Tensor | None = None) -> torch.Tensor:
        return self.trunk(x, task)

    def forward(self, images: torch.Tensor, task: torch.Tensor | None = None) -> torch.Tensor:
        return self.encode(self.preprocess(images), task)

    def gradcam_layer(self) -> nn.Module:
        return self.trunk.layer4

    @classmethod
    def _from_pretrained(cls, *, model_id: str, map_location: str = "cpu", strict: bool = True, config=None, **kwargs):
        return load_pretrained(cls, BCZConfig, model_id, config, map_location, strict, **kwargs)


class BCZPolicy(nn.Module, PyTorchModelHubMixin, library_name="ucmr_policy", tags=["bcz", "policy"]):
    """π(a | s, z): FiLM image features + proprioception -> MLP -> action; `loss` is BC + language regression."""

    def __init__(self, config: BCZConfig | None = None):
        super().__init__()
        self.config = config = config or BCZConfig()
        self._hub_mixin_config = config
        self.encoder = BCZEncoder(config)
        layers, width = [], self.encoder.feature_dim + config.proprio_dim
        for hidden in config.hidden_sizes:
            layers += [nn.Linear(width, hidden), nn.ReLU(inplace=True)]
            width = hidden
        self.head = nn.Sequential(*layers, nn.Linear(width, config.action_dim))

    def forward(self, images: torch.Tensor, proprio: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W), proprio (B, proprio_dim), task (B, task_dim) -> actions (B, action_dim)."""
        feats = self.encoder(images, task)
        return self.head(torch.cat([feats, proprio.to(feats.device, feats.dtype)], dim=-1))

    def loss(
        self,
        images: torch.Tensor,
        proprio: torch.Tensor,
        actions: torch.Tensor,
        video: torch.Tensor | None = None,
        lang: torch.Tensor | None = None,
        rng: np.random.Generator | None = None,
        generator: torch.Generator | None = None,
        sample_task: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """BC on (image, proprio, action) samples, each with its task's demo video and/or sentence embedding.

        `video` (K, T, 3, H, W) or a list of K videos and `lang` (K, lang_dim) hold K task examples;
        `sample_task` (B,) says which one conditions each sample (default: example b conditions sample
        b, K = B), so a video shared by many samples is encoded once. The policy is conditioned on the
        `condition_on` embedding (plus noise in training mode); the language regression over the K
        examples is added when both are given. `rng` draws the video subsample, `generator` the
        embedding noise. Returns {"loss", "bc", "lang_regression"}."""
        cfg = self.config
        z_video = None if video is None else self.encoder.task_from_video(video, rng)
        z_lang = None if lang is None else self.encoder.task_from_language(lang)
        task = z_video if cfg.condition_on == "video" else z_lang
        if task is None:
            raise ValueError(f"condition_on={cfg.condition_on!r} needs the {cfg.condition_on} of each sample")
        if sample_task is not None:
            task = task[sample_task.to(task.device)]
        if self.training and cfg.task_noise_std > 0:
            noise = torch.randn(task.shape, generator=generator).to(task.device)
            task = task + cfg.task_noise_std * noise
        pred = self(images, proprio, task)
        actions = actions.to(pred.device, pred.dtype)
        if cfg.bc_loss == "huber":
            bc = F.huber_loss(pred, actions, delta=cfg.huber_delta)
        else:
            bc = F.mse_loss(pred, actions)
        reg = pred.new_zeros(())
        if z_video is not None and z_lang is not None:
            reg = language_regression_loss(z_video, z_lang)
        return {"loss": cfg.bc_weight * bc + cfg.lang_regression_weight * reg, "bc": bc, "lang_regression": reg}

    @classmethod
    def _from_pretrained(cls, *, model_id: str, map_location: str = "cpu", strict: bool = True, config=None, **kwargs):
        return load_pretrained(cls, BCZConfig, model_id, config, map_location, strict, **kwargs)


@register_encoder("bcz")
def make_bcz_encoder(path: str | None = None, **config_kwargs) -> BCZEncoder:
    """A saved BC-Z encoder (local dir / Hub id), or a fresh one from BCZConfig fields."""
    return saved_or_new(BCZEncoder.from_pretrained, lambda **kw: BCZEncoder(BCZConfig(**kw)), path, config_kwargs)


# ---------------------------------------------------------------------------------- pre-training
@dataclass
class BCZTrainConfig(ResumableTrainConfig):
    model: BCZConfig = field(default_factory=BCZConfig)
    steps: int = 50_000  # BC-Z's gin configs
    batch_size: int = 32  # BC-Z's gin configs
    videos_per_batch: int = 4  # demos per step; each gives batch_size / videos_per_batch samples (ours)
    lr: float = 2.5e-4  # BC-Z's gin configs (Adam)
    output_dir: str = "outputs/bcz"

    def __post_init__(self):
        problems = self.problems()
        if self.videos_per_batch < 1 or self.videos_per_batch > self.batch_size:
            problems.append(
                f"videos_per_batch must be in [1, batch_size={self.batch_size}], got {self.videos_per_batch}"
            )
        if problems:
            raise ValueError("invalid BC-Z training config: " + "; ".join(problems))


BCZ_RESUME_KEYS = ("model", "batch_size", "videos_per_batch", "lr", "seed")


def _padded(x: torch.Tensor, width: int, what: str) -> torch.Tensor:
    if x.shape[1] > width:
        raise ValueError(f"{what} of width {x.shape[1]} exceed the model's {width}")
    return F.pad(x.float(), (0, width - x.shape[1]))


def train_bcz(
    cfg: BCZTrainConfig,
    videos: list[torch.Tensor],
    states: list[torch.Tensor],
    actions: list[torch.Tensor],
    lang: torch.Tensor,
    device: str | torch.device = "cpu",
) -> tuple[BCZPolicy, list[dict]]:
    """Multi-task BC-Z on demos: videos (T_i, 3, H, W) uint8 with their states (T_i, P_i) and actions
    (T_i, A_i), and each demo's instruction embedding `lang` (N, lang_dim); demos with equal
    instructions are one task. Resumable; writes `output_dir/policy` and `output_dir/encoder`.

    Step s (its own seeds, so a resumed run repeats the uninterrupted one) draws `videos_per_batch`
    demos and from each `batch_size / videos_per_batch` random frames with their state and action.
    Each demo's samples are conditioned on the video of *another* demo of its task (its own video
    would show the policy the rest of the very trajectory it imitates), and that video's embedding
    regresses onto the task's sentence (BC-Z's language regression). States and actions narrower than
    `proprio_dim` / `action_dim` are zero-padded: one model across tasks whose state sizes differ.
    Returns (policy, history rows of mean losses)."""
    n, m = len(videos), cfg.model
    if not n or not len(states) == len(actions) == n or lang.shape != (n, m.lang_dim):
        raise ValueError(f"need N videos, states, actions and lang (N, {m.lang_dim}); got {len(videos)}, "
                         f"{len(states)}, {len(actions)}, {tuple(lang.shape)}")  # fmt: skip
    for v, st, a in zip(videos, states, actions, strict=True):
        if v.ndim != 4 or len(v) < m.video_frames or not len(st) == len(a) == len(v):
            raise ValueError(f"a demo needs >= {m.video_frames} frames (T, 3, H, W) and one state and action "
                             f"per frame; got video {tuple(v.shape)}, states {len(st)}, actions {len(a)}")  # fmt: skip
    states = [_padded(x, m.proprio_dim, "states") for x in states]
    actions = [_padded(x, m.action_dim, "actions") for x in actions]
    _, task_of = torch.unique(lang, dim=0, return_inverse=True)
    out = Path(cfg.output_dir)
    fingerprint = tensor_fingerprint(*videos, *states, *actions, lang)
    torch.manual_seed(cfg.seed)
    policy = BCZPolicy(m).to(device)
    optimizer = torch.optim.Adam([p for p in policy.parameters() if p.requires_grad], lr=cfg.lr)
    k = min(cfg.videos_per_batch, n)
    per_demo = [cfg.batch_size // k + (i < cfg.batch_size % k) for i in range(k)]

    def step_loss(step: int) -> dict[str, torch.Tensor]:
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step)
        rng = np.random.default_rng([cfg.seed, step])
        demos = torch.randperm(n, generator=gen)[:k].tolist()
        images, proprio, target, conditions = [], [], [], []
        for d, count in zip(demos, per_demo):
            rows = torch.randint(0, len(videos[d]), (count,), generator=gen)
            images.append(videos[d][rows])
            proprio.append(states[d][rows])
            target.append(actions[d][rows])
            others = torch.nonzero((task_of == task_of[d]) & (torch.arange(n) != d)).flatten()
            pick = torch.randint(0, len(others), (1,), generator=gen) if len(others) else None
            conditions.append(d if pick is None else int(others[pick]))
        return policy.loss(
            torch.cat(images).to(device), torch.cat(proprio).to(device), torch.cat(target).to(device),
            video=[videos[c].to(device) for c in conditions], lang=lang[conditions].to(device), rng=rng,
            generator=gen, sample_task=torch.repeat_interleave(torch.arange(k), torch.tensor(per_demo)),
        )  # fmt: skip

    history = train_resumable(policy, optimizer, cfg, step_loss, keys=BCZ_RESUME_KEYS, fingerprint=fingerprint,
                              desc="bc-z")  # fmt: skip
    policy.save_pretrained(out / "policy")
    policy.encoder.save_pretrained(out / "encoder")
    return policy, history
