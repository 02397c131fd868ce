"""Resumable training checkpoints, safetensors only (no pickle): model, optimizer, progress.

Layout of `<output_dir>/checkpoints/last/`:
  model.safetensors      model state dict (incl. BN running stats)
  optimizer.safetensors  optimizer tensors; param groups and scalars in the file's JSON metadata
  state.json             {"stage", "epoch" (epochs finished in that stage), "config"}
A new checkpoint is written next to the old one and swapped in by renames, so a kill at any moment
leaves a complete checkpoint behind.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file


def optimizer_state_to_safetensors(state: dict) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    tensors, scalars = {}, {}
    for pid, per_param in state["state"].items():
        for key, value in per_param.items():
            if torch.is_tensor(value):
                tensors[f"{pid}.{key}"] = value.detach().cpu().contiguous()
            else:
                scalars[f"{pid}.{key}"] = value
    meta = {"param_groups": json.dumps(state["param_groups"]), "scalars": json.dumps(scalars)}
    return tensors, meta


def optimizer_state_from_safetensors(path: Path) -> dict:
    with safe_open(str(path), "pt") as f:
        meta = f.metadata()
    state: dict[int, dict] = {}
    for name, value in load_file(str(path)).items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = value
    for name, value in json.loads(meta["scalars"]).items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = value
    return {"state": state, "param_groups": json.loads(meta["param_groups"])}


@dataclass
class ResumableTrainConfig:
    """The settings `train_resumable` reads, and the checks every pre-training config shares
    (`problems`; a subclass adds its model and its own checks, then raises once)."""

    steps: int = 1000
    batch_size: int = 16
    lr: float = 1e-4  # Adam
    seed: int = 0
    output_dir: str = "outputs/pretrain"
    save_every: int = 1000  # steps between checkpoints (and history rows)
    resume: bool = True  # continue from output_dir/checkpoints/last if it exists
    progress: bool = True

    def problems(self) -> list[str]:
        out = [f"{name} must be >= 1, got {getattr(self, name)}"
               for name in ("steps", "batch_size", "save_every") if getattr(self, name) < 1]  # fmt: skip
        if self.lr <= 0:
            out.append(f"lr must be > 0, got {self.lr}")
        return out


def tensor_fingerprint(*tensors: torch.Tensor | None) -> str:
    """A hash of the shapes and bytes of the training tensors (None skipped): what `resume_point` compares."""
    h = hashlib.sha1()
    for t in tensors:
        if t is not None:
            h.update(str(tuple(t.shape)).encode())
            h.update(t.detach().cpu().contiguous().view(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def saved_weights_fingerprint(encoder_dir: str | Path) -> str | None:
    """A hash of a saved encoder's tensors (key order fixed), None where it has none: equal across sessions
    iff the weights are, so results made on rebuilt encoders can say whether they share one build."""
    from safetensors.torch import load_file

    path = Path(encoder_dir) / "model.safetensors"
    if not path.exists():
        return None
    state = load_file(path)
    return tensor_fingerprint(*(state[k] for k in sorted(state)))


class CheckpointManager:
    def __init__(self, output_dir: str | Path):
        self.root = Path(output_dir) / "checkpoints"
        self.last = self.root / "last"

    def _complete(self, d: Path) -> bool:
        return all((d / f).is_file() for f in ("model.safetensors", "optimizer.safetensors", "state.json"))

    def find(self) -> Path | None:
        """The newest complete checkpoint ("last", or "last.old" if a kill hit the swap)."""
        for d in (self.last, self.root / "last.old"):
            if self._complete(d):
                return d
        return None

    def save(self, model: torch.nn.Module, optimizer: torch.optim.Optimizer, state: dict) -> Path:
        tmp, old = self.root / "last.tmp", self.root / "last.old"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        save_file(
            {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
            str(tmp / "model.safetensors"),
        )
        tensors, meta = optimizer_state_to_safetensors(optimizer.state_dict())
        save_file(tensors, str(tmp / "optimizer.safetensors"), metadata=meta)
        (tmp / "state.json").write_text(json.dumps(state, indent=2, default=str))
        shutil.rmtree(old, ignore_errors=True)
        if self.last.exists():
            self.last.rename(old)
        tmp.rename(self.last)
        shutil.rmtree(old, ignore_errors=True)
        return self.last

    @staticmethod
    def load_state(ckpt: Path) -> dict:
        return json.loads((ckpt / "state.json").read_text())

    @staticmethod
    def load_model(ckpt: Path, model: torch.nn.Module) -> None:
        model.load_state_dict(load_file(str(ckpt / "model.safetensors")), strict=True)

    @staticmethod
    def load_optimizer(ckpt: Path, optimizer: torch.optim.Optimizer) -> None:
        optimizer.load_state_dict(optimizer_state_from_safetensors(ckpt / "optimizer.safetensors"))

    def resume_point(
        self, config: dict, keys: tuple[str, ...], fingerprint: str, resume: bool
    ) -> tuple[Path, dict] | None:
        """(checkpoint, its state) to continue a run with `config` on data `fingerprint`, or None if there
        is none; one error if resuming is off or the checkpoint was made with other `keys` or data."""
        found = self.find()
        if found is None:
            return None
        if not resume:
            where = self.root.parent
            raise ValueError(f"{where} already has a checkpoint ({found}); pass resume=True or another output_dir")
        state = self.load_state(found)
        now = json.loads(json.dumps(config, default=str))
        different = [k for k in keys if state["config"].get(k) != now.get(k)]
        if state.get("data_fingerprint") != fingerprint:
            different.append("training data")
        if different:
            raise ValueError(f"checkpoint in {self.root.parent} was made with a different {', '.join(different)}")
        return found, state


def train_resumable(model: torch.nn.Module, optimizer: torch.optim.Optimizer, cfg, step_loss, *,
                    keys: tuple[str, ...], fingerprint: str, desc: str) -> list[dict]:  # fmt: skip
    """Steps `start..cfg.steps` of `step_loss(step) -> {"loss": ..., other parts}` (the loss is minimised),
    continuing `cfg.output_dir`'s checkpoint when there is one (`resume_point` checks `keys` and data).
    Every `cfg.save_every` steps and at the end: a history row of the parts' means, and a checkpoint.
    `step_loss` draws from seeds of its step alone, so a resumed run repeats the uninterrupted one.
    Returns the history (rows of earlier calls included)."""
    from tqdm.auto import tqdm

    ckpt = CheckpointManager(cfg.output_dir)
    start, history = 0, []
    resumed = ckpt.resume_point(dataclasses.asdict(cfg), keys, fingerprint, cfg.resume)
    if resumed is not None:
        found, state = resumed
        ckpt.load_model(found, model)
        ckpt.load_optimizer(found, optimizer)
        start, history = state["step"], state["history"]
    model.train()
    window: list[dict[str, float]] = []
    for step in tqdm(range(start, cfg.steps), desc=desc, initial=start, total=cfg.steps, disable=not cfg.progress):
        parts = step_loss(step)
        optimizer.zero_grad(set_to_none=True)
        parts["loss"].backward()
        optimizer.step()
        window.append({k: float(v.detach()) for k, v in parts.items()})
        if (step + 1) % cfg.save_every == 0 or step + 1 == cfg.steps:
            history.append({"step": step + 1} | {k: sum(r[k] for r in window) / len(window) for k in window[0]})
            window = []
            state = {"step": step + 1, "config": dataclasses.asdict(cfg), "data_fingerprint": fingerprint}
            ckpt.save(model, optimizer, state | {"history": history})
    return history
