"""Frame choices shared by the video encoders (EC², BC-Z): which frames of a demonstration they read."""

from __future__ import annotations

import numpy as np


def subsample_keep_ends(num_frames: int, n: int = 20, rng: np.random.Generator | None = None) -> np.ndarray:
    """n sorted frame indices of a num_frames video, always with the first and the last frame.

    With `rng` the n - 2 interior frames are a random distinct subset (a training subsample, EC² A.1
    and BC-Z); without, they are evenly spaced (deterministic, for evaluation)."""
    if n < 2:
        raise ValueError(f"a subsample keeping the first and last frame needs n >= 2, got {n}")
    if num_frames < n:
        raise ValueError(f"a video of {num_frames} frames is shorter than the {n}-frame window")
    if rng is None:
        return np.round(np.linspace(0, num_frames - 1, n)).astype(np.int64)
    interior = rng.choice(np.arange(1, num_frames - 1), size=n - 2, replace=False)
    return np.sort(np.concatenate([[0, num_frames - 1], interior])).astype(np.int64)
