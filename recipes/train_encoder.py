"""Train the UCMR image encoder (Task-Performer Mixup -> ConLoss -> CroMLoss) and save it.

    python recipes/train_encoder.py --config_path recipes/configs/encoder_cpu.yaml --dataset.root DATA
    python recipes/train_encoder.py --config_path recipes/configs/encoder_cpu.yaml --dataset.synthetic=true
    accelerate launch --num_processes 2 recipes/train_encoder.py --config_path CONFIG --dataset.root DATA

Rerunning the same command after a kill continues from <output_dir>/checkpoints/last. The trained
encoder lands in <output_dir>/encoder (save_pretrained: model.safetensors + config.json).
"""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path

# Idle OpenMP threads sleep instead of spinning: on a small shared CPU box spinning threads slowed
# training steps up to 10x. Must be set before torch loads OpenMP; an explicit setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

try:
    import ucmr_policy  # noqa: F401
except ImportError:  # running from a checkout that is not pip-installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import draccus  # noqa: E402

from ucmr_policy.encoders.train import EncoderTrainConfig, train  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    cfg = draccus.parse(EncoderTrainConfig, args=argv)  # handles --config_path; unknown keys are errors
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    result = train(cfg)
    if result.is_main_process:
        print(json.dumps({"output_dir": cfg.output_dir, **result.metrics}))
    return result.metrics


if __name__ == "__main__":
    main()
