"""Dataset card: what is in a ucmr dataset, how it was made, and how good its audio labels are.

The same text goes into the local README.md (written at finalize) and to the Hub (as LeRobot's card
template's `dataset_description`), so a dataset describes itself wherever it is.
"""

from __future__ import annotations

import json
from pathlib import Path

from data_tools.media import BLANK_IMAGES, CAMERA_IMAGES, IMAGE_SOURCE_FIELD, IMAGE_SOURCES_FIELD, STILL_IMAGES
from data_tools.schema import NO_GROUND_TRUTH, read_dataset_meta, read_episode_records
from ucmr_policy.audio.formants import FORMANT_FEATURE_NAMES
from ucmr_policy.audio.labeler import LABELER_VERSION
from ucmr_policy.audio.listener import ListenerConfig
from ucmr_policy.constants import (
    ACTION_KEY,
    AUDIO_KEY,
    CONTINUOUS_ACTION_NAMES,
    DATASET_FILE,
    EPISODES_FILE,
    FORMANTS_KEY,
    FPS,
    GT_LABEL_KEY,
    IMAGE_KEY,
    LABEL_KEY,
    LABEL_NAMES,
    LABELER_FILE,
    MASK_KEY,
    PERFORMER_KEY,
    PERFORMER_NAMES,
    RESONANCE_KEY,
    STATE_KEY,
    WINDOW_S,
)

DEFAULT_LICENSE = "apache-2.0"
PAPER = "Robot imitation from multimodal observation with unsupervised cross-modal representation (UCMR)"

_WINDOW_MS = round(WINDOW_S * 1000)
_CONTEXT = ListenerConfig().context_windows  # the windows each resonance_hz value is the median over
_MEANING = {
    IMAGE_KEY: f"camera frame, {FPS} Hz (HWC uint8; AV1 video or PNG)",
    AUDIO_KEY: f"the {_WINDOW_MS} ms mono audio window that ends at the frame, float32 in [-1, 1]",
    FORMANTS_KEY: f"formant features of that window: {', '.join(FORMANT_FEATURE_NAMES)}",
    RESONANCE_KEY: (
        "the air-column resonance the listener (`ucmr_policy/audio/listener.py`) hears, in Hz; 0 where none is "
        f"heard. Causal: from that window and earlier ones only (a median over it and the {_CONTEXT - 1} before, "
        "a ridge path and a noise floor carried forward), as a robot hears it online. It rises as the vessel "
        "fills; `ucmr_policy.physics.fill_ml_from_resonance` turns it into ml given the container's height and "
        "radius"
    ),
    LABEL_KEY: "audio class from the unsupervised labeler: " + ", ".join(f"{i} {n}" for i, n in enumerate(LABEL_NAMES)),
    PERFORMER_KEY: ", ".join(f"{code} {name}" for code, name in sorted(PERFORMER_NAMES.items())),
    STATE_KEY: "joint positions (UR5: 6 joints + gripper; human arm: 7 joints)",
    MASK_KEY: "1 where `action` is a real robot action, 0 for humans (imitation from observation)",
    ACTION_KEY: (
        f"end-effector velocity ({', '.join(CONTINUOUS_ACTION_NAMES)}) as fractions of max speed; zeros for humans"
    ),
    GT_LABEL_KEY: f"EVALUATION ONLY: the simulator's ground-truth audio class ({NO_GROUND_TRUTH} for real recordings)",
}


def card_description(root: str | Path, license: str = DEFAULT_LICENSE) -> str:
    """Markdown body of the card, from the dataset's own metadata files."""
    root = Path(root)
    meta = read_dataset_meta(root)
    info = json.loads((root / "meta" / "info.json").read_text())
    lines = [
        f"Multimodal pouring demonstrations for reproducing *{PAPER}*: images and the {_WINDOW_MS} ms audio "
        "window of every frame, formant features, the air-column resonance a listener hears in it, and audio "
        "labels (noise / pour-in / pour-out) that come from an unsupervised labeler, not from people.",
        "",
        "## How it was made",
        "",
        *_provenance_lines(meta),
        "",
        "## Contents",
        "",
        *_contents_lines(meta, info),
        *_placeholder_image_lines(root),
        "",
        "## Audio labels",
        "",
        *_label_lines(meta),
        "",
        "## Schema",
        "",
        "| key | dtype | shape | meaning |",
        "|---|---|---|---|",
        *(
            f"| `{key}` | {ft['dtype']} | {tuple(ft['shape'])} | {_MEANING[key]} |"
            for key, ft in info["features"].items()
            if key in _MEANING
        ),
        "",
        *_USAGE_LINES,
        "",
        f"License: {license}.",
    ]
    return "\n".join(lines)


def _provenance_lines(meta: dict) -> list[str]:
    source = meta.get("source")
    if source == "simulator":
        cfg = meta.get("collect_config", {})
        return [
            "Collected with `ucmr-collect` in the ucmr MuJoCo UR5 pouring simulator (procedural "
            "pouring sound driven by the simulated flow).",
            f"Task `{', '.join(cfg.get('tasks', []))}`, cup `{cfg.get('cup')}`, {cfg.get('demos')} "
            f"demonstrations by a scripted `{cfg.get('demo_performer')}` "
            f"(success fraction {cfg.get('success_fraction')}), "
            f"{cfg.get('explore_episodes')} robot exploration episodes of {cfg.get('explore_steps')} frames, "
            f"{cfg.get('aux_episodes')} empty-handed waving episodes of {cfg.get('aux_steps')} frames per "
            f"performer; seed {cfg.get('seed')} (episode k of a kind always has the same seed).",
        ]
    if source == "recordings":
        sources = meta.get("sources", [])
        images = meta.get(IMAGE_SOURCES_FIELD) or [CAMERA_IMAGES] * len(sources)
        placeholder = {
            STILL_IMAGES: f" (audio only: every image is the still `{meta.get('still')}`, not a camera frame)",
            BLANK_IMAGES: " (audio only: every image is black, not a camera frame)",
        }
        return [
            "Converted with `ucmr-convert` from real recordings (performer: human, no actions):",
            "",
            *(f"- `{s}`{placeholder.get(kind, '')}" for s, kind in zip(sources, images, strict=True)),
        ]
    if source == "merge":
        return ["Merged with `ucmr-merge` from:", "", *(f"- `{s}`" for s in meta.get("sources", []))]
    return ["(no provenance recorded)"]


def _contents_lines(meta: dict, info: dict) -> list[str]:
    return [
        f"- {meta.get('episodes', info.get('total_episodes'))} episodes, "
        f"{meta.get('frames', info.get('total_frames'))} frames at {info.get('fps')} Hz; "
        f"audio {meta.get('sample_rate')} Hz mono; images {meta.get('image_size')} px "
        f"({meta.get('image_storage')})",
        *(f"- {k}: {v}" for k, v in (meta.get("counts") or {}).items()),
        *(f"- frames labelled {k}: {v}" for k, v in (meta.get("label_counts") or {}).items()),
    ]


def _placeholder_image_lines(root: Path) -> list[str]:
    """A warning where some episodes' images are not camera frames (audio-only recordings, merged or not)."""
    records = read_episode_records(root)
    episodes = [r.episode_index for r in records if r.extra.get(IMAGE_SOURCE_FIELD, CAMERA_IMAGES) != CAMERA_IMAGES]
    if not episodes:
        return []
    return [
        f"- **not for image training:** episodes {', '.join(map(str, episodes))} come from audio-only recordings; "
        f"their images are placeholders (episode record `extra.{IMAGE_SOURCE_FIELD}`: `{STILL_IMAGES}` or "
        f"`{BLANK_IMAGES}`), for labelling and inspection only",
    ]


ROBUSTNESS_FILE = Path(__file__).resolve().parents[1] / "results" / "labeler_robustness.json"
CITATION_BIBTEX = """```bibtex
@article{xu_ucmr,
  title  = {Robot imitation from multimodal observation with unsupervised cross-modal representation},
  author = {Xu, Xuanhui and You, Mingyu and Zhou, Hongjun and He, Bin}
}
```"""


def _label_lines(meta: dict) -> list[str]:
    """How the labels were made, how robust that labeler measured, and its agreement with the simulator."""
    lab = meta.get("labeler") or {}
    acc = lab.get("accuracy_vs_simulator") or {}
    kinds = lab.get("kinds_found")
    version = lab.get("version", 1)
    method = (
        "labels each window from the recording itself: windows near the recording's own noise floor are "
        "noise; a loud window whose resonance climbs within its episode (the air column shortens as the "
        "vessel fills) is pour-in; loud without a climbing resonance is pour-out; a Viterbi pass keeps "
        "labels from flickering. "
        if version == LABELER_VERSION
        else "(the formant labeler, an earlier version) clustered per-window formant features and named "
        "the loud clusters by whether the lowest formant climbs within episodes. "
    )
    lines = [
        f"An unsupervised labeler (`ucmr_policy/audio/labeler.py`, version {version}, saved in "
        f"`{LABELER_FILE}`) "
        + method
        + (f"It found these kinds of loud sound here: {', '.join(kinds)}. " if kinds else "")
        + (
            "It was fitted on this dataset."
            if lab.get("fitted_here")
            else f"It was fitted elsewhere: `{lab.get('source')}`."
        )
    ]
    lines += _robustness_lines() if version == LABELER_VERSION else []
    if not acc:
        return lines
    lines += [
        "",
        f"Agreement with the simulator's ground truth (`{GT_LABEL_KEY}`):",
        "",
        "| frames | windows | accuracy | noise | pour-in | pour-out |",
        "|---|---|---|---|---|---|",
    ]
    for part, table in acc.items():
        rec = table["recall"]
        cells = [f"{rec[n]:.3f}" if rec[n] is not None else "-" for n in LABEL_NAMES]
        lines.append(f"| {part} | {table['n_windows']} | {table['accuracy']:.4f} | " + " | ".join(cells) + " |")
    return [*lines, "", "(per-class columns are recalls)"]


def _robustness_lines() -> list[str]:
    """The labeler's measured held-out accuracy (results/labeler_robustness.json), where the repo has it."""
    if not ROBUSTNESS_FILE.exists():
        return []

    data = json.loads(ROBUSTNESS_FILE.read_text())
    cells = []
    for source, r in data.get("sources", {}).items():
        clean, phone = (r["presets"].get(p, {}).get("accuracy") for p in ("clean", "phone"))
        if clean is not None and phone is not None:
            cells.append(f"{source} {100 * clean:.1f} % clean / {100 * phone:.1f} % phone-like")
    if not cells:
        return []
    return [
        "",
        "Measured robustness of this labeler version on held-out episodes (`"
        + data.get("command", "")
        + "`): "
        + "; ".join(cells)
        + ".",
    ]


_USAGE_LINES = [
    "Per-episode metadata (kind demo/explore/aux, outcome, success, cup, material, target volume, "
    f"seed) is in `{EPISODES_FILE}`; dataset-level metadata (sample rate, provenance, labeler "
    f"accuracy) in `{DATASET_FILE}`. LeRobot 0.6.1 has no audio modality, so audio travels as a "
    f"float32 feature with its sample rate in the feature's `info`. `{GT_LABEL_KEY}` is top level on "
    "purpose: LeRobot's policy preprocessor drops it, so it can never leak into training.",
    "",
    "## Load",
    "",
    "```python",
    "from lerobot.datasets import LeRobotDataset",
    "ds = LeRobotDataset(repo_id)            # or LeRobotDataset('local/name', root=path)",
    "from data_tools.schema import read_episode_records",
    "episodes = read_episode_records(ds.root)",
    "```",
]


def make_card(
    root: str | Path,
    repo_id: str | None = None,
    license: str = DEFAULT_LICENSE,
    tags: list[str] | None = None,
):
    """The full LeRobot dataset card (YAML header + template) with our description."""
    from lerobot.datasets.io_utils import load_info
    from lerobot.datasets.utils import create_lerobot_dataset_card

    return create_lerobot_dataset_card(
        tags=["ucmr", "audio", "multimodal", "pouring", *(tags or [])],
        dataset_info=load_info(Path(root)),
        license=license,
        repo_id=repo_id,
        dataset_description=card_description(root, license),
        paper=PAPER,
        citation_bibtex=CITATION_BIBTEX,
    )


def write_local_card(root: str | Path, license: str = DEFAULT_LICENSE) -> Path:
    path = Path(root) / "README.md"
    path.write_text(str(make_card(root, read_dataset_meta(root).get("repo_id"), license)))
    return path
