"""Few-shot BC (EC² appendix A.3, R3M's evaluation protocol): a frozen representation and a small head.

    frames (current, and for EC² the 9 before) --representation (frozen)--> r
    concat(r, proprioception) -> BatchNorm -> Linear 256 -> tanh -> Linear 256 -> tanh -> Linear -> action

Representations:
  ec2     the EC² language model's embodied representation m_t of the current and past frames,
          prompted by the instruction: the sentence's embedding, or the speaker's message of a
          demonstration video (`set_instruction`);
  bcz     BC-Z's FiLM ResNet, pre-trained by multi-task BC, on the current frame, FiLM-conditioned
          on the instruction's task embedding (the sentence through its language projection, or a
          demonstration video through its video encoder): BC-Z's features through the same head;
  others  a frozen image encoder's features of the current frame (R3M, UCMR, ...), beside a
          one-layer representation of the instruction (the sentence's embedding, or the mean
          features of a demonstration video), as the appendix does for R3M (D.2).
The instruction is computed once and saved as a buffer, so `lerobot-eval` needs no sentence encoder.
One policy learns one task, so its instruction is the same in every frame; it tells the head nothing
the task does not, and a multi-task head would be where it matters.

`forward` is the BC loss lerobot-train optimises (mean squared error on the continuous action); the
head follows R3M's FCNetwork (tanh, last layer scaled by 0.01). `select_action` keeps the encodings of
the last `history` frames itself (reset clears them; the first frame of an episode fills the window).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from pathlib import Path

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import nn

from ucmr_policy.constants import ACTION_KEY
from ucmr_policy.encoders import make_encoder
from ucmr_policy.encoders.clips import subsample_keep_ends
from ucmr_policy.fewshot import bcz, r3m  # noqa: F401  (register "bcz", "r3m" with make_encoder)
from ucmr_policy.fewshot.ec2 import EC2Config, EC2Model, Message
from ucmr_policy.fewshot.policies.fewshot_bc.configuration_fewshot_bc import FewShotBCConfig
from ucmr_policy.fewshot.policies.fewshot_bc.processor_fewshot_bc import make_fewshot_bc_pre_post_processors


def bc_head(in_dim: int, hidden: list[int], out_dim: int) -> nn.Sequential:
    """BatchNorm on the input, then a tanh MLP whose last layer starts small (R3M's FCNetwork)."""
    layers: list[nn.Module] = [nn.BatchNorm1d(in_dim)]
    for h in hidden:
        layers += [nn.Linear(in_dim, h), nn.Tanh()]
        in_dim = h
    last = nn.Linear(in_dim, out_dim)
    with torch.no_grad():
        last.weight.mul_(0.01)
        last.bias.mul_(0.01)
    return nn.Sequential(*layers, last)


class Representation(nn.Module):
    """A frozen representation as two parts: `per_frame` (the costly encoder, once per frame) and
    `combine` (over the last `history` frames' encodings), so a rollout or a demo encodes each frame
    once however long the history. Subclasses give `frozen` (the module that never trains), `language`
    (the instruction is a sentence, else a video), the `prompt` buffer and `video_prompt`."""

    language: bool
    conditions_frames = False  # True: per_frame depends on the instruction (BC-Z's FiLM)

    @torch.no_grad()
    def set_instruction(self, sentence: torch.Tensor | None = None, video: torch.Tensor | None = None) -> None:
        # the frozen model in eval mode: a training-mode pass would sample the speaker's message and
        # move the frozen BatchNorm statistics, which the demos were (or will be) encoded without
        self.frozen.eval()
        self.prompt.copy_(self.language_prompt(sentence) if self.language else self.video_prompt(video))

    def language_prompt(self, sentence: torch.Tensor) -> torch.Tensor:
        """A sentence embedding as the saved prompt (itself, unless the representation maps it)."""
        return sentence.reshape(self.prompt.shape)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, T, 3, H, W) -> (B, dim)."""
        b, t = frames.shape[:2]
        return self.combine(self.per_frame(frames.flatten(0, 1)).view(b, t, -1))


class EC2Representation(Representation):
    """(B, T, 3, H, W) frames, oldest first -> m_t (B, width), prompted by the saved instruction."""

    def __init__(self, config: FewShotBCConfig):
        super().__init__()
        self.model = EC2Model(EC2Config(**config.representation_config))
        c = self.model.config
        if config.history != c.history:
            raise ValueError(f"the policy's history ({config.history}) must be the EC² model's ({c.history})")
        self.language = config.prompt_kind == "language"
        self.kind = "language" if self.language else "emergent"
        shape = (c.language_dim,) if self.language else (c.max_tokens, c.vocab_size)
        self.register_buffer("prompt", torch.zeros(shape))
        self.dim = c.width

    @property
    def frozen(self) -> nn.Module:
        return self.model

    def video_prompt(self, video: torch.Tensor) -> torch.Tensor:
        """The speaker's message of a demo video (video_frames frames, first and last kept, evenly spaced)."""
        keep = torch.as_tensor(subsample_keep_ends(len(video), self.model.config.video_frames))
        return self.model.message(self.model.encode_video(video[keep][None].to(self.prompt.device))).onehot[0]

    def per_frame(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) -> (N, frame_dim): the frame encoder, the costly part, once per frame."""
        return self.model.frame_encoder(frames)

    def combine(self, latents: torch.Tensor) -> torch.Tensor:
        """(B, history, frame_dim) latents, oldest first -> m_t (B, width)."""
        b = len(latents)
        if self.kind == "language":
            prompt = self.prompt.expand(b, -1)
        else:
            onehot = self.prompt.expand(b, -1, -1)
            prompt = Message(onehot, onehot.argmax(-1))
        return self.model.lm.represent(prompt, self.kind, latents)


class FrameRepresentation(Representation):
    """(B, 1, 3, H, W) -> concat(frozen encoder features, Linear(instruction)) (B, feature_dim + instruction_dim)."""

    def __init__(self, config: FewShotBCConfig):
        super().__init__()
        self.encoder = make_encoder(config.representation, **config.representation_config)
        d = self.encoder.feature_dim
        self.register_buffer("prompt", torch.zeros(config.language_dim if config.prompt_kind == "language" else d))
        self.instruction = nn.Linear(len(self.prompt), config.instruction_dim)
        self.language = config.prompt_kind == "language"
        self.dim = d + config.instruction_dim

    @property
    def frozen(self) -> nn.Module:
        return self.encoder

    def video_prompt(self, video: torch.Tensor) -> torch.Tensor:
        """A demo video's mean features."""
        return self.encoder(video.to(self.prompt.device)).mean(0)

    def per_frame(self, frames: torch.Tensor) -> torch.Tensor:
        return self.encoder(frames)

    def combine(self, features: torch.Tensor) -> torch.Tensor:
        """(B, 1, feature_dim) -> (B, dim): the current frame's features beside the instruction's."""
        current = features[:, -1]
        return torch.cat([current, self.instruction(self.prompt).expand(len(current), -1)], dim=-1)


class BCZRepresentation(Representation):
    """(B, 1, 3, H, W) -> BC-Z's FiLM-ResNet features of the current frame (B, feature_dim), conditioned
    on the saved task embedding of the instruction."""

    conditions_frames = True

    def __init__(self, config: FewShotBCConfig):
        super().__init__()
        self.encoder = make_encoder("bcz", **config.representation_config)
        self.language = config.prompt_kind == "language"
        self.register_buffer("prompt", torch.zeros(self.encoder.config.task_dim))
        self.dim = self.encoder.feature_dim

    @property
    def frozen(self) -> nn.Module:
        return self.encoder

    def language_prompt(self, sentence: torch.Tensor) -> torch.Tensor:
        return self.encoder.task_from_language(sentence.reshape(1, -1).to(self.prompt.device))[0]

    def video_prompt(self, video: torch.Tensor) -> torch.Tensor:
        """The video encoder's task embedding of a demo video (video_frames frames, ends kept, evenly spaced)."""
        return self.encoder.task_from_video(video[None].to(self.prompt.device))[0]

    def per_frame(self, frames: torch.Tensor) -> torch.Tensor:
        return self.encoder(frames, self.prompt.expand(len(frames), -1))

    def combine(self, features: torch.Tensor) -> torch.Tensor:
        return features[:, -1]


REPRESENTATION_CLASSES = {"ec2": EC2Representation, "bcz": BCZRepresentation}  # the rest: FrameRepresentation


def _read_representation(config: FewShotBCConfig) -> nn.Module | None:
    """The trained model at `representation_path`, its architecture written into the config."""
    if config.representation_path is None:
        return None
    if config.representation == "ec2":
        module = EC2Model.load(config.representation_path)
    else:
        module = make_encoder(config.representation, path=config.representation_path)
    fields = dataclasses.asdict(module.config)
    fields.pop("pretrained_path", None)
    config.representation_config = fields  # (an EC² model's history must match --policy.history: checked)
    return module


class FewShotBCPolicy(PreTrainedPolicy):
    config_class = FewShotBCConfig
    name = "fewshot_bc"

    def __init__(self, config: FewShotBCConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        trained = _read_representation(config) if not config.representation_config else None
        self.representation = REPRESENTATION_CLASSES.get(config.representation, FrameRepresentation)(config)
        self._frozen.requires_grad_(False)
        self._frozen.eval()  # always: see `train`
        state_dim = config.input_features[config.state_key].shape[0]
        action_dim = config.output_features[ACTION_KEY].shape[0]
        self.head = bc_head(self.representation.dim + state_dim, config.hidden_dims, action_dim)
        self._frames: deque = deque(maxlen=config.history)
        if trained is not None:  # a new policy from a trained representation (e.g. lerobot-train)
            self.load_representation_weights(trained)
            if config.prompt_kind == "language" and config.instruction:
                from ucmr_policy.fewshot.sentence import load_sentence_encoder

                self.set_instruction(sentence=load_sentence_encoder().encode(config.instruction)[0])

    @property
    def _frozen(self) -> nn.Module:
        """The frozen part: the EC² model, BC-Z's encoder, or the image encoder (the instruction layer trains)."""
        return self.representation.frozen

    def train(self, mode: bool = True):
        super().train(mode)
        self._frozen.eval()  # frozen: its BatchNorm statistics and dropout never move
        return self

    def set_instruction(self, sentence: torch.Tensor | None = None, video: torch.Tensor | None = None) -> None:
        """The task's instruction: a (language_dim,) sentence embedding, or a (T, 3, H, W) demo video."""
        if self.config.prompt_kind == "language":
            width = self.config.language_dim
            if sentence is None or sentence.numel() != width:
                raise ValueError(f"a language instruction is a ({width},) sentence embedding")
        elif video is None or video.ndim != 4:
            raise ValueError("a video instruction is one (T, 3, H, W) demonstration video")
        self.representation.set_instruction(sentence, video)

    def load_representation_weights(self, module: nn.Module) -> None:
        """Copy a trained EC2Model / encoder in (architectures must match: one clear error if not)."""
        what = f"weights do not fit the policy's {self.config.representation} representation"
        try:
            missing, unexpected = self._frozen.load_state_dict(module.state_dict(), strict=False)
        except RuntimeError as err:  # shapes differ
            raise ValueError(f"{what}: {str(err).splitlines()[1].strip()} ...") from err
        if missing or unexpected:
            raise ValueError(f"{what}: missing {missing[:5]}, unexpected {unexpected[:5]}")

    def save_folder(self, directory: str | Path) -> None:
        """A complete LeRobot pretrained-policy folder: config, weights and the two processors."""
        self.save_pretrained(directory)
        pre, post = make_fewshot_bc_pre_post_processors(self.config)
        pre.save_pretrained(directory)
        post.save_pretrained(directory)

    def get_optim_params(self):
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self) -> None:
        self._frames.clear()

    def represent(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, T, 3, H, W) or (B, 3, H, W) frames -> the representation (B, dim); only the instruction
        layer of a frame representation has gradients."""
        if frames.ndim == 4:
            frames = frames[:, None]
        return self.representation(frames.to(self.representation.prompt.device))

    def act(self, representation: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """The head on precomputed representations (B, dim) and proprioception (B, state_dim)."""
        return self.head(torch.cat([representation, state.to(representation)], dim=-1))

    def forward(self, batch: dict[str, torch.Tensor], reduction: str = "mean"):
        state = batch[self.config.state_key]
        state = state[:, -1] if state.ndim == 3 else state
        predicted = self.act(self.represent(batch[self.config.image_key]), state)
        loss = F.mse_loss(predicted, batch[ACTION_KEY].reshape(len(state), -1), reduction="none").mean(-1)
        info = {"bc_loss": float(loss.detach().mean())}
        return (loss, info) if reduction == "none" else (loss.mean(), info)

    @torch.no_grad()
    def select_action(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        frame = batch[self.config.image_key]
        frame = frame[:, -1] if frame.ndim == 5 else frame
        encoded = self.representation.per_frame(frame.to(self.representation.prompt.device))
        if not self._frames:  # the first frame of an episode fills the history
            self._frames.extend([encoded] * self.config.history)
        else:
            self._frames.append(encoded)
        representation = self.representation.combine(torch.stack(list(self._frames), dim=1))
        state = batch[self.config.state_key]
        return self.act(representation, state[:, -1] if state.ndim == 3 else state)

    def predict_action_chunk(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        return self.select_action(batch)[:, None]
