"""How much a labeler change moves a dataset's labels -> JSON (nothing in the dataset is rewritten).

    ucmr-labeler-change --root outputs/datasets/cpu_v2/water \
        --out results/labeler_change_cpu_water.json

Fits the current labeler on the dataset's audio, as finalize would, and compares its labels with
the ones stored in the dataset (made by whichever labeler finalized it): frame agreement overall and
per class, and each labeling's agreement with the simulator's truth where the dataset has it. This
is the evidence `ucmr-reproduce` cites when it accepts parts trained on the older labels.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class LabelerChangeConfig:
    root: str = "outputs/datasets/cpu_v2/water"
    out: str = "results/labeler_change_cpu_water.json"
    labeler: dict = field(default_factory=dict)  # LabelerConfig overrides (default: the defaults)


def run(cfg: LabelerChangeConfig) -> dict:
    from data_tools.dataset import read_columns
    from data_tools.finalize import read_tracks
    from data_tools.schema import read_dataset_meta
    from ucmr_policy.audio.labeler import AudioLabeler, LabelerConfig, accuracy_table
    from ucmr_policy.constants import GT_LABEL_KEY, LABEL_KEY, LABEL_NAMES, LABELER_FILE

    root = Path(cfg.root)
    config = LabelerConfig(**cfg.labeler)
    tracks = read_tracks(root, config.resonance)
    stored = read_columns(root, [LABEL_KEY, GT_LABEL_KEY])
    sample_rate = read_dataset_meta(root)["sample_rate"]
    new = AudioLabeler.fit(tracks, sample_rate, config).predict(tracks)
    old = stored[LABEL_KEY]
    truth = stored[GT_LABEL_KEY]
    old_labeler = json.loads((root / LABELER_FILE).read_text())
    out = {
        "dataset": str(root),
        "frames": int(len(old)),
        "stored_labeler_version": old_labeler.get("version"),
        "new_labeler_config": asdict(config),
        "agreement": float(np.mean(new == old)),
        "agreement_by_stored_class": {
            LABEL_NAMES[c]: float(np.mean(new[old == c] == c)) for c in range(len(LABEL_NAMES)) if (old == c).any()
        },
        "stored_vs_simulator": accuracy_table(old, truth) if (truth >= 0).any() else None,
        "new_vs_simulator": accuracy_table(new, truth) if (truth >= 0).any() else None,
    }
    path = Path(cfg.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    from data_tools.cli import run_cli

    def body(cfg: LabelerChangeConfig) -> None:
        out = run(cfg)
        print(json.dumps({k: out[k] for k in ("dataset", "frames", "agreement")} | {"out": cfg.out}))

    return run_cli(LabelerChangeConfig, body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
