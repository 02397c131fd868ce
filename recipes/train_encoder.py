"""Train the UCMR image encoder (Task-Performer Mixup -> ConLoss -> CroMLoss) and save it.

    ucmr-train-encoder --config_path recipes/configs/encoder_cpu.yaml --dataset.root DATA
    ucmr-train-encoder --config_path recipes/configs/encoder_cpu.yaml --dataset.synthetic=true
    accelerate launch --num_processes 2 recipes/train_encoder.py --config_path CONFIG --dataset.root DATA

The config is the encoder's `EncoderTrainConfig` (recipes/configs/encoder_<scale>.yaml) plus
`--dataset.*`, where the frames come from (`EncoderDataConfig`, which every encoder recipe reads).
Rerunning the same command after a kill continues from <output_dir>/checkpoints/last. The trained
encoder lands in <output_dir>/encoder (save_pretrained: model.safetensors + config.json).
"""

from __future__ import annotations

from data_tools.cli import ConfigError, run_cli

# isort: split

import json
from dataclasses import dataclass, field

from data_tools.encoder_data import load_encoder_training_set
from ucmr_policy.encoders.data import EncoderTrainingSet
from ucmr_policy.encoders.train import EncoderTrainConfig, train
from ucmr_policy.testing.synthetic_encoder_data import SyntheticEncoderDataConfig, make_synthetic_training_set


@dataclass
class EncoderDataConfig:
    """The frames an encoder recipe trains or evaluates on."""

    root: str | None = None  # a local ucmr LeRobot dataset
    repo_id: str | None = None  # a Hub dataset repo id (with root too: the frames of both)
    synthetic: bool = False  # the cartoon of ucmr_policy.testing instead: smoke runs only, no result
    synthetic_cfg: SyntheticEncoderDataConfig = field(default_factory=SyntheticEncoderDataConfig)

    @property
    def name(self) -> str:
        """What the results say the data was."""
        return "synthetic" if self.synthetic else " + ".join(s for s in (self.root, self.repo_id) if s)

    def load(self) -> EncoderTrainingSet:
        if self.synthetic:
            return make_synthetic_training_set(self.synthetic_cfg)
        if self.root is None and self.repo_id is None:
            raise ConfigError("no dataset: give --dataset.root or --dataset.repo_id (or --dataset.synthetic=true)")
        return load_encoder_training_set([self.root] if self.root else None, [self.repo_id] if self.repo_id else None)


@dataclass
class TrainEncoderConfig(EncoderTrainConfig):
    dataset: EncoderDataConfig = field(default_factory=EncoderDataConfig)


def run(cfg: TrainEncoderConfig) -> dict:
    """Train on the configured frames; print and return the held-out metrics."""
    result = train(cfg, cfg.dataset.load())
    if result.is_main_process:
        print(json.dumps({"output_dir": cfg.output_dir, **result.metrics}))
    return result.metrics


def main(argv: list[str] | None = None) -> int:
    return run_cli(TrainEncoderConfig, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
