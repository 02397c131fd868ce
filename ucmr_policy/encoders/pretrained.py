"""One `from_pretrained` body for every model here that saves with huggingface_hub's mixin.

A saved model is `model.safetensors` + `config.json` (the config dataclass's fields only), in a local
directory or a Hub repo. Loading rebuilds the architecture from the config with `pretrained_path`
cleared (the weights come from the checkpoint, so an ImageNet file named at training time is never
read again, nor warned about) and loads the weights strictly: safetensors only, no pickle.
"""

from __future__ import annotations

import dataclasses
import os

from huggingface_hub import constants, hf_hub_download

from ucmr_policy.encoders.backbones import weights_from_checkpoint

HUB_KWARGS = ("revision", "cache_dir", "force_download", "local_files_only", "token")


def load_pretrained(cls, config_cls, model_id: str, config, map_location: str = "cpu", strict: bool = True, **kwargs):
    """What `cls._from_pretrained(model_id=..., config=..., **hub kwargs)` returns for a `config_cls` model."""
    if isinstance(config, dict):
        fields = {f.name for f in dataclasses.fields(config_cls)}
        config = config_cls(**{k: v for k, v in config.items() if k in fields})
    config = config or config_cls()
    if any(f.name == "pretrained_path" for f in dataclasses.fields(config)):
        config = dataclasses.replace(config, pretrained_path=None)
    with weights_from_checkpoint():
        model = cls(config)
    if os.path.isdir(model_id):
        model_file = os.path.join(model_id, constants.SAFETENSORS_SINGLE_FILE)
    else:
        hub = {k: kwargs[k] for k in HUB_KWARGS if k in kwargs}
        model_file = hf_hub_download(repo_id=model_id, filename=constants.SAFETENSORS_SINGLE_FILE, **hub)
    return cls._load_as_safetensor(model, model_file, map_location, strict)


def saved_or_new(load, build, path: str | None, config_kwargs: dict):
    """An encoder factory's body: `load(path)` for a saved model, else `build(**config_kwargs)`."""
    if path is None:
        return build(**config_kwargs)
    if config_kwargs:
        raise ValueError("pass either a saved model's path or config fields, not both")
    return load(path)
