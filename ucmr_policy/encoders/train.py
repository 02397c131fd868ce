"""UCMR training (paper §3.2-3.3, §4.1.1): Task-Performer Mixup, then ConLoss (SimSiam), then CroMLoss.

    result = train(EncoderTrainConfig(...), training_set)   # training_set: an EncoderTrainingSet

The caller builds the training set (`data_tools.encoder_data.load_encoder_training_set` reads a
ucmr dataset); `recipes/train_encoder.py` is the command line. Stage "con" trains backbone + head +
SimSiam projector/predictor; stage "crom" trains backbone + head + classifier. Either can have 0
epochs (Table I's Net1 / Net2). Whole episodes are held out for evaluation (`holdout`). A checkpoint
is written after every epoch and a rerun with the same config and data continues after the last
finished epoch. All randomness of an epoch (order, aux partners, mixing weights, views) comes from a
generator seeded by (seed, stage, epoch), so a resumed run reproduces the uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from accelerate import Accelerator
from accelerate.utils import set_seed
from torch import nn
from tqdm.auto import tqdm

from ucmr_policy.encoders.augment import AugmentConfig, augment_batch
from ucmr_policy.encoders.checkpoint import CheckpointManager
from ucmr_policy.encoders.data import EncoderTrainingSet
from ucmr_policy.encoders.evaluate import (
    classifier_predictions,
    heldout_accuracy,
    heldout_accuracy_by_performer,
    linear_probe_predictions,
    to_model_tensor,
)
from ucmr_policy.encoders.mixup import MixupConfig, TaskPerformerMixup
from ucmr_policy.encoders.simsiam import simsiam_loss
from ucmr_policy.encoders.ucmr import UCMREncoder, UCMREncoderConfig

logger = logging.getLogger(__name__)
STAGES = ("con", "crom")
LR_SCHEDULES = ("cosine", "constant")
MIXED_PRECISION = ("no", "fp16", "bf16")
# config sections a resumed run must share with its checkpoint (besides the training data itself)
RESUME_KEYS = ("model", "holdout", "seed", "lr", "lr_schedule")


@dataclass
class StageConfig:
    epochs: int
    batch_size: int  # global batch (split over processes)


@dataclass
class HoldoutConfig:
    fraction: float = 0.2  # share of episodes (per performer) held out for evaluation
    seed: int = 0  # seeds the split only: every training seed sees the same held-out episodes


@dataclass
class EncoderTrainConfig:
    model: UCMREncoderConfig = field(default_factory=UCMREncoderConfig)
    holdout: HoldoutConfig = field(default_factory=HoldoutConfig)
    mixup: MixupConfig = field(default_factory=MixupConfig)
    con: StageConfig = field(default_factory=lambda: StageConfig(epochs=100, batch_size=64))  # §4.1.1
    crom: StageConfig = field(default_factory=lambda: StageConfig(epochs=400, batch_size=32))  # §4.1.1
    con_aug: AugmentConfig = field(default_factory=AugmentConfig)  # §3.3 view augmentations
    # CroM stage: mixup only plus flips (the paper names no augmentation for it)
    crom_aug: AugmentConfig = field(default_factory=lambda: dataclasses.replace(AugmentConfig.none(), flip_p=0.5))
    lr: float = 2e-4  # §4.1.1: Adam, initial learning rate 0.0002
    # "initial": the paper decays it but does not say how; we use a per-stage cosine to 0, set each
    # epoch from the epoch number (so a resumed run gets the same rates). "constant" keeps lr.
    lr_schedule: str = "cosine"
    weight_decay: float = 0.0
    seed: int = 0
    output_dir: str = "outputs/encoder"
    resume: bool = True  # continue from output_dir/checkpoints/last if it exists
    eval_every: int = 0  # held-out eval every k epochs of the crom stage (0: only at the end)
    mixed_precision: str = "no"  # accelerate: "no" | "fp16" | "bf16"
    cpu: bool = False  # force CPU even if a GPU is visible
    num_threads: int | None = None  # torch CPU threads (None: torch's default)
    progress: bool = True  # tqdm bars

    def __post_init__(self):
        """Fail at parse time, not mid-run: one error listing every bad field."""
        problems = []
        if self.lr_schedule not in LR_SCHEDULES:
            problems.append(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.mixed_precision not in MIXED_PRECISION:
            problems.append(f"mixed_precision must be one of {MIXED_PRECISION}, got {self.mixed_precision!r}")
        if not 0.0 < self.holdout.fraction < 1.0:
            problems.append(f"holdout.fraction must be in (0, 1), got {self.holdout.fraction}")
        for stage in STAGES:
            sc = getattr(self, stage)
            if sc.epochs < 0 or sc.batch_size < 1:
                problems.append(f"{stage} needs epochs >= 0 and batch_size >= 1, got {sc}")
        if self.eval_every < 0:
            problems.append(f"eval_every must be >= 0, got {self.eval_every}")
        if problems:
            raise ValueError("invalid encoder training config: " + "; ".join(problems))


@dataclass
class TrainResult:
    model: UCMREncoder
    metrics: dict
    epochs_run: list[tuple[str, int]]  # (stage, epoch) pairs trained in this call, 1-based
    history: list[dict]
    is_main_process: bool = True  # metrics and files come from the main process only


def set_stage(model: UCMREncoder, stage: str) -> list[nn.Parameter]:
    """Freeze the head the stage does not use (so DDP sees no unused parameters); return trainables."""
    model.simsiam_head.requires_grad_(stage == "con")
    model.classifier.requires_grad_(stage == "crom")
    model.backbone.requires_grad_(True)
    model.head.requires_grad_(True)
    return [p for p in model.parameters() if p.requires_grad]


class _ConStep(nn.Module):
    """Eq. 2: two augmented views of each mixed image, symmetric negative cosine with stop-grad."""

    def __init__(self, model: UCMREncoder, aug: AugmentConfig):
        super().__init__()
        self.model, self.aug = model, aug

    def forward(self, mixed, labels, generator):
        size = self.model.image_size
        v1 = augment_batch(mixed, self.aug, size, generator)
        v2 = augment_batch(mixed, self.aug, size, generator)
        return simsiam_loss(*self.model.simsiam_outputs(v1, v2))


class _CroMStep(nn.Module):
    """Eq. 3: cross-entropy between the classifier's 3 logits and the audio label of the mixed image."""

    def __init__(self, model: UCMREncoder, aug: AugmentConfig):
        super().__init__()
        self.model, self.aug = model, aug

    def forward(self, mixed, labels, generator):
        x = augment_batch(mixed, self.aug, self.model.image_size, generator)
        return F.cross_entropy(self.model.logits(x), labels)


def stage_lr(base_lr: float, schedule: str, epoch: int, n_epochs: int) -> float:
    """Learning rate of 1-based `epoch` of a stage of `n_epochs` epochs."""
    if schedule == "constant":
        return base_lr
    if schedule == "cosine":
        return 0.5 * base_lr * (1.0 + math.cos(math.pi * (epoch - 1) / n_epochs))
    raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {schedule!r}")


def _epoch_seed(seed: int, stage: str, epoch: int) -> int:
    return (seed * 1_000_003 + STAGES.index(stage) * 10_007 + epoch) % (2**63)


class Trainer:
    """Holds the tensors, the accelerator and the checkpoints for one training run."""

    def __init__(self, cfg: EncoderTrainConfig, data: EncoderTrainingSet):
        self.cfg = cfg
        if cfg.num_threads:
            torch.set_num_threads(cfg.num_threads)
        data = data.validate()
        self.data_fingerprint = data.fingerprint()
        self.train_set, self.held_set = data.split_by_episode(cfg.holdout.fraction, cfg.holdout.seed)
        self.acc = Accelerator(cpu=cfg.cpu, mixed_precision=cfg.mixed_precision)
        self.device = self.acc.device
        for stage in STAGES:
            bs = getattr(cfg, stage).batch_size
            if bs % self.acc.num_processes:
                raise ValueError(f"{stage}.batch_size={bs} is not divisible by {self.acc.num_processes} processes")
        set_seed(cfg.seed)
        self.model = UCMREncoder(cfg.model)
        if self.acc.num_processes > 1 and self.device.type == "cuda":
            self.model = nn.SyncBatchNorm.convert_sync_batchnorm(self.model)  # SimSiam uses SyncBN
        self.model.to(self.device)
        size = cfg.model.image_size
        self.images = to_model_tensor(self.train_set.images, size)
        self.performer = torch.as_tensor(self.train_set.performer)
        self.labels = torch.as_tensor(self.train_set.audio_label)
        self.held_images = to_model_tensor(self.held_set.images, size)
        aux = to_model_tensor(data.aux_images, size).to(self.device)
        self.mixup = TaskPerformerMixup(aux, torch.as_tensor(data.aux_performer), cfg.mixup)
        self.mixup.check_pools(self.performer)
        self.ckpt = CheckpointManager(cfg.output_dir)
        self.out = Path(cfg.output_dir)
        self.history: list[dict] = []

    # -- checkpoints -------------------------------------------------------------------------------
    def _resume_point(self) -> tuple[str, int] | None:
        """(stage, epochs finished in it) of the checkpoint to continue, after checking it is this run's."""
        found = self.ckpt.find()
        if found is None:
            return None
        if not self.cfg.resume:
            raise ValueError(
                f"{self.out} already has a checkpoint ({found}); pass --resume=true to continue it "
                "or choose another --output_dir"
            )
        state = self.ckpt.load_state(found)
        saved = state["config"]
        now = json.loads(json.dumps(dataclasses.asdict(self.cfg), default=str))
        different = [f"`{key}` config" for key in RESUME_KEYS if saved.get(key) != now.get(key)]
        if state.get("data_fingerprint") != self.data_fingerprint:
            different.append("training data")
        if different:
            raise ValueError(
                f"checkpoint in {self.out} was trained with a different {', '.join(different)}; "
                "use another --output_dir or the original config and data"
            )
        self.ckpt.load_model(found, self.model)
        self.history = state.get("history", [])
        logger.info("resuming after %s epoch %d", state["stage"], state["epoch"])
        return state["stage"], state["epoch"]

    def _save(self, stage: str, epoch: int, optimizer) -> None:
        self.acc.wait_for_everyone()
        if self.acc.is_main_process:
            state = {
                "stage": stage,
                "epoch": epoch,
                "config": dataclasses.asdict(self.cfg),
                "data_fingerprint": self.data_fingerprint,
                "history": self.history,
            }
            self.ckpt.save(self.model, optimizer, state)
        self.acc.wait_for_everyone()

    # -- evaluation --------------------------------------------------------------------------------
    def heldout_predictions(self, probe: bool = False) -> dict[str, np.ndarray]:
        """Predicted classes of the held-out frames, "mixed" (the proxy task as trained, a fixed draw
        of aux partners) and "unmixed" (the raw frames): by the classification module, or (`probe`)
        by a linear probe fitted on the frozen features of the mixed training frames (Table I's Net1)."""
        perf = torch.as_tensor(self.held_set.performer)
        if probe:
            return linear_probe_predictions(
                self.model, self.images, self.performer, self.labels.numpy(), self.held_images, perf,
                self.mixup, self.device, seed=self.cfg.seed,
            )  # fmt: skip
        return {
            key: classifier_predictions(self.model, self.held_images, perf, mix, self.device)
            for key, mix in (("mixed", self.mixup), ("unmixed", None))
        }

    def evaluate(self, probe: bool = False) -> dict:
        """Held-out-episode accuracy on mixed and unmixed frames (see `heldout_predictions`)."""
        predictions, labels = self.heldout_predictions(probe), self.held_set.audio_label
        return heldout_accuracy(predictions, labels) | heldout_accuracy_by_performer(
            predictions, labels, self.held_set.performer
        )

    # -- training ----------------------------------------------------------------------------------
    def make_stage(self, stage: str):
        """(step module, optimizer) of a stage, unused head frozen; the caller runs accelerator.prepare."""
        params = set_stage(self.model, stage)
        optimizer = torch.optim.Adam(params, lr=self.cfg.lr, weight_decay=self.cfg.weight_decay)
        step_cls, aug = (_ConStep, self.cfg.con_aug) if stage == "con" else (_CroMStep, self.cfg.crom_aug)
        return step_cls(self.model, aug), optimizer

    def train_step(self, step_module, optimizer, idx: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """One optimisation step on frames `idx`: gather, mixup, (augment), forward, backward, Adam."""
        x = self.images[idx].to(self.device, non_blocking=True)
        mixed = self.mixup(x, self.performer[idx].to(self.device), generator=gen)
        loss = step_module(mixed, self.labels[idx].to(self.device), gen)
        optimizer.zero_grad(set_to_none=True)
        self.acc.backward(loss)
        optimizer.step()
        return loss.detach()

    def _run_epoch(self, step_module, optimizer, stage: str, epoch: int) -> float:
        """Mean loss of one pass over this process's share of the frames, in the epoch's seeded order."""
        cfg, acc = self.cfg, self.acc
        seed = _epoch_seed(cfg.seed, stage, epoch)
        order = torch.randperm(len(self.images), generator=torch.Generator().manual_seed(seed))
        per_rank = len(order) // acc.num_processes
        order = order[acc.process_index * per_rank : (acc.process_index + 1) * per_rank]
        gen = torch.Generator(device=self.device).manual_seed(seed + 7919 * acc.process_index)
        bs = getattr(cfg, stage).batch_size // acc.num_processes
        n_batches = max(1, len(order) // bs)  # drop the ragged last batch (BN needs full batches)
        losses = []
        bar = tqdm(
            range(n_batches),
            desc=f"{stage} {epoch}/{getattr(cfg, stage).epochs}",
            leave=False,
            disable=not (cfg.progress and acc.is_local_main_process),
        )
        for b in bar:
            loss = self.train_step(step_module, optimizer, order[b * bs : (b + 1) * bs], gen)
            losses.append(loss)
            if b % 10 == 0:
                bar.set_postfix(loss=f"{loss.item():.4f}")
        return float(torch.stack(losses).mean())

    def _train_epoch(self, step_module, optimizer, stage: str, epoch: int) -> None:
        """Set the epoch's rate, train, log a history row (with a periodic eval), write the checkpoint."""
        cfg, n_epochs = self.cfg, getattr(self.cfg, stage).epochs
        t0 = time.perf_counter()
        lr = stage_lr(cfg.lr, cfg.lr_schedule, epoch, n_epochs)
        for group in optimizer.param_groups:
            group["lr"] = lr
        loss = self._run_epoch(step_module, optimizer, stage, epoch)
        row = {"stage": stage, "epoch": epoch, "lr": lr, "loss": loss, "seconds": time.perf_counter() - t0}
        periodic = stage == "crom" and cfg.eval_every and epoch % cfg.eval_every == 0
        if periodic and epoch < n_epochs and self.acc.is_main_process:
            row.update(self.evaluate())
        self.history.append(row)
        if self.acc.is_main_process:
            logger.info("%s", json.dumps(row))
        self._save(stage, epoch, optimizer)

    def _train_stage(self, stage: str, start: int, on_epoch_end) -> list[tuple[str, int]]:
        """Epochs start+1 .. n of a stage (the optimizer state of a resumed stage comes from the checkpoint)."""
        step_module, optimizer = self.make_stage(stage)
        if start > 0:
            self.ckpt.load_optimizer(self.ckpt.find(), optimizer)
        step_module, optimizer = self.acc.prepare(step_module, optimizer)
        self.model.train()
        done = []
        for epoch in range(start + 1, getattr(self.cfg, stage).epochs + 1):
            self._train_epoch(step_module, optimizer, stage, epoch)
            done.append((stage, epoch))
            if on_epoch_end is not None:
                on_epoch_end(stage, epoch)
        del step_module, optimizer
        self.acc.free_memory()  # drop the stage's DDP wrapper before the next stage re-wraps the model
        return done

    def fit(self, on_epoch_end: Callable[[str, int], None] | None = None) -> TrainResult:
        """Train the stages from where the checkpoint (if any) left off; evaluate; save the encoder."""
        done_stage, done_epoch = self._resume_point() or (STAGES[0], 0)
        epochs_run = []
        for stage in STAGES[STAGES.index(done_stage) :]:  # stages before the checkpoint's are finished
            start = done_epoch if stage == done_stage else 0
            if start < getattr(self.cfg, stage).epochs:
                epochs_run += self._train_stage(stage, start, on_epoch_end)
        return self._finish(epochs_run)

    def _finish(self, epochs_run: list[tuple[str, int]]) -> TrainResult:
        # rank 0's weights are the ones saved (BN running stats are per process without SyncBN)
        main = self.acc.is_main_process
        metrics = self.evaluate() if self.cfg.crom.epochs > 0 and main else {}
        if main:
            self.model.save_pretrained(self.out / "encoder")
            (self.out / "metrics.json").write_text(json.dumps(metrics, indent=2))
            (self.out / "history.json").write_text(json.dumps(self.history, indent=2))
        return TrainResult(self.model, metrics, epochs_run, self.history, main)


def train(
    cfg: EncoderTrainConfig,
    data: EncoderTrainingSet,
    on_epoch_end: Callable[[str, int], None] | None = None,
) -> TrainResult:
    """Train (or continue training) a UCMR encoder on `data`; see the module docstring."""
    return Trainer(cfg, data).fit(on_epoch_end)
