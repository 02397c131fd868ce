"""Data tools of ucmr: multimodal LeRobot v3 datasets (collect, convert, label, inspect, merge, share).

The dataset's keys, codes and meta file names are contract constants (`ucmr_policy.constants`); the
feature set built from them, its checks and the sidecar files live in `data_tools.schema`, and every
tool takes them from those two modules. Writing is crash safe (`data_tools.store`); labels are filled
in by `data_tools.finalize` once every episode is in.
"""

import logging
import os
import warnings


def quiet_third_party() -> None:
    """Keep CLI output readable: LeRobot's torchcodec fallback warning and datasets' bars are noise here."""
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 (LeRobot's default encoder) logs every setting at info
    os.environ["HF_DATASETS_DISABLE_PROGRESS_BARS"] = "1"  # LeRobot re-enables bars after its own suppression
    warnings.filterwarnings("ignore", message="Cannot enable progress bars")
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
    for name in ("lerobot", "datasets", "huggingface_hub"):
        logging.getLogger(name).setLevel(logging.WARNING)
    try:
        import av.logging

        av.logging.set_level(av.logging.ERROR)  # ffmpeg's "moving the moov atom" chatter per video
    except ImportError:  # pragma: no cover
        pass
    try:
        import datasets

        datasets.disable_progress_bars()
    except ImportError:  # pragma: no cover
        pass
