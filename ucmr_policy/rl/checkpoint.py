"""Training-state checkpoints in safetensors + JSON (no pickle), written atomically.

Protocol. `save_state(dir, tensors, scalars)` writes `state.safetensors` and `state.json` into a
hidden sibling and renames it over `dir`, so a kill leaves either the previous checkpoint or the new
one, never half of one. Optimizer state is flattened by `optimizer_to_state` into tensors (moments,
step counts) plus JSON (param groups), and restored exactly by `optimizer_from_state`.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

STATE_TENSORS = "state.safetensors"
STATE_JSON = "state.json"


def save_state(directory: str | Path, tensors: dict[str, torch.Tensor], scalars: dict, extra=None) -> None:
    """Atomically replace `directory` with one holding the tensors and scalars; `extra(tmp)` may add files."""
    directory = Path(directory)
    tmp = directory.with_name(f".{directory.name}.tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    # clone: a state dict may share storage between keys (safetensors refuses shared tensors)
    save_file({k: v.detach().cpu().clone().contiguous() for k, v in tensors.items()}, str(tmp / STATE_TENSORS))
    (tmp / STATE_JSON).write_text(json.dumps(scalars, indent=1, sort_keys=True))
    if extra is not None:
        extra(tmp)
    old = directory.with_name(f".{directory.name}.old")
    if old.exists():
        shutil.rmtree(old)
    if directory.exists():
        os.replace(directory, old)
    os.replace(tmp, directory)
    if old.exists():
        shutil.rmtree(old)


def load_state(directory: str | Path) -> tuple[dict[str, torch.Tensor], dict]:
    directory = Path(directory)
    return load_file(str(directory / STATE_TENSORS)), json.loads((directory / STATE_JSON).read_text())


def optimizer_to_state(optimizer: torch.optim.Optimizer, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
    sd = optimizer.state_dict()
    tensors, per_param = {}, {}
    for idx, state in sd["state"].items():
        plain = {}
        for key, value in state.items():
            if torch.is_tensor(value):
                tensors[f"{prefix}.{idx}.{key}"] = value
            else:
                plain[key] = value
        per_param[str(idx)] = plain
    return tensors, {"param_groups": sd["param_groups"], "plain_state": per_param}


def optimizer_from_state(
    optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], scalars: dict, prefix: str
) -> None:
    state: dict[int, dict] = {}
    for name, value in tensors.items():
        if name.startswith(prefix + "."):
            idx, key = name[len(prefix) + 1 :].split(".", 1)
            state.setdefault(int(idx), {})[key] = value
    for idx, plain in scalars["plain_state"].items():
        state.setdefault(int(idx), {}).update(plain)
    optimizer.load_state_dict({"state": state, "param_groups": scalars["param_groups"]})


def generator_state(generator: torch.Generator) -> torch.Tensor:
    return generator.get_state()


def restore_generator(generator: torch.Generator, state: torch.Tensor) -> None:
    generator.set_state(state.to(torch.uint8))
