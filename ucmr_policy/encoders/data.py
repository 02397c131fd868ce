"""What encoder training consumes: frames, their audio labels and performers, and the aux mixup pools.

Plain numpy arrays so the trainer does not depend on where the frames came from: a ucmr LeRobot
dataset (`data_tools.encoder_data.load_encoder_training_set`), the simulator, or the synthetic
cartoon of `ucmr_policy.testing`. Whoever builds one hands it to `ucmr_policy.encoders.train`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from ucmr_policy.constants import LABEL_NAMES, NUM_CLASSES, PERFORMER_NAMES


@dataclass
class EncoderTrainingSet:
    images: np.ndarray  # (N, H, W, 3) uint8 training frames (human demos + robot observations)
    audio_label: np.ndarray | None  # (N,) int64 in {0: noise, 1: pour in, 2: pour out}
    performer: np.ndarray  # (N,) int64, 0 = human, 1 = robot
    episode_index: np.ndarray  # (N,) int64, unique across performers; used for held-out splits
    aux_images: np.ndarray  # (M, H, W, 3) uint8 empty-handed "waving" frames for Task-Performer Mixup
    aux_performer: np.ndarray  # (M,) int64, 0 = human, 1 = robot

    def __len__(self) -> int:
        return len(self.images)

    def validate(self) -> EncoderTrainingSet:
        """Raise one ValueError listing every problem, before any training starts."""
        n = len(self.images)
        problems = []
        if self.images.ndim != 4 or self.images.shape[-1] != 3 or self.images.dtype != np.uint8:
            problems.append(f"images must be (N, H, W, 3) uint8, got {self.images.shape} {self.images.dtype}")
        if n == 0:
            problems.append("no training images")
        problems += self._label_problems()
        for name in ("performer", "episode_index"):
            if len(getattr(self, name)) != n:
                problems.append(f"{name} has {len(getattr(self, name))} entries for {n} images")
        bad_perf = sorted(set(np.unique(self.performer).tolist()) - set(PERFORMER_NAMES))
        if bad_perf:
            problems.append(f"performer tags must be one of {PERFORMER_NAMES}, got {bad_perf}")
        problems += self._aux_problems()
        if problems:
            raise ValueError("invalid encoder training set:\n  - " + "\n  - ".join(problems))
        return self

    def _label_problems(self) -> list[str]:
        labels = self.audio_label
        if labels is None or len(labels) == 0:
            return ["no audio labels: the proxy task needs one audio class per frame (noise/pour in/pour out)"]
        problems = []
        if len(labels) != len(self.images):
            problems.append(f"audio_label has {len(labels)} entries for {len(self.images)} images")
        bad = sorted(set(np.unique(labels).tolist()) - set(range(NUM_CLASSES)))
        if bad:
            problems.append(f"audio labels outside {set(range(NUM_CLASSES))} ({', '.join(LABEL_NAMES)}): {bad[:10]}")
        present = sorted(set(np.unique(labels).tolist()) & set(range(NUM_CLASSES)))
        if len(present) < 2:
            names = [LABEL_NAMES[c] for c in present]
            problems.append(f"only one audio class present ({names}); the proxy task needs at least two")
        return problems

    def _aux_problems(self) -> list[str]:
        """The aux pools must match the frames and hold the other performer of every training performer."""
        problems = []
        if len(self.aux_images) != len(self.aux_performer):
            problems.append(f"{len(self.aux_images)} aux images but {len(self.aux_performer)} aux performer tags")
        if len(self.aux_images) and (
            self.aux_images.ndim != 4
            or self.aux_images.shape[1:] != self.images.shape[1:]
            or self.aux_images.dtype != np.uint8
        ):
            problems.append(
                f"aux images must be uint8 {self.images.shape[1:]}, got {self.aux_images.shape} {self.aux_images.dtype}"
            )
        for p in sorted(set(np.unique(self.performer).tolist()) & set(PERFORMER_NAMES)):
            other = 1 - p
            if not np.any(self.aux_performer == other):
                problems.append(
                    f"no auxiliary {PERFORMER_NAMES[other]} images: Task-Performer Mixup mixes every "
                    f"{PERFORMER_NAMES[p]} frame with an empty-handed {PERFORMER_NAMES[other]} frame"
                )
        return problems

    def fingerprint(self) -> str:
        """A hash of every array, so a resumed training run can refuse data other than its own."""
        digest = hashlib.blake2b(digest_size=16)
        for name in ("images", "audio_label", "performer", "episode_index", "aux_images", "aux_performer"):
            array = np.ascontiguousarray(getattr(self, name))
            digest.update(f"{name}{array.shape}{array.dtype}".encode())
            digest.update(array.reshape(-1).view(np.uint8))
        return digest.hexdigest()

    def subset(self, rows: np.ndarray) -> EncoderTrainingSet:
        """The frames `rows` selects (a boolean mask, or indices in the order wanted); aux pools are shared."""
        return EncoderTrainingSet(
            self.images[rows],
            self.audio_label[rows],
            self.performer[rows],
            self.episode_index[rows],
            self.aux_images,
            self.aux_performer,
        )

    def split_by_episode(
        self, holdout_fraction: float = 0.2, seed: int = 0
    ) -> tuple[EncoderTrainingSet, EncoderTrainingSet]:
        """(train, held-out) with whole episodes held out, the same fraction per performer.

        Whole episodes, because neighbouring frames of one episode are near-duplicates; per performer,
        so both splits contain human and robot frames; stratified by audio class, so a class that only
        some episodes have (pour out: the failed demos) is held out too when the count allows. Aux
        pools are unlabeled and shared by both.
        """
        if not 0.0 < holdout_fraction < 1.0:
            raise ValueError(f"holdout_fraction must be in (0, 1), got {holdout_fraction}")
        rng = np.random.default_rng(seed)
        held = []
        for p in np.unique(self.performer):
            eps = np.unique(self.episode_index[self.performer == p])
            if len(eps) < 2:
                raise ValueError(f"need >= 2 {PERFORMER_NAMES.get(int(p), p)} episodes to hold one out")
            k = min(max(1, round(holdout_fraction * len(eps))), len(eps) - 1)
            held.extend(self._stratified_episodes(rng.permutation(eps), k))
        mask = np.isin(self.episode_index, held)
        return self.subset(~mask), self.subset(mask)

    def _stratified_episodes(self, shuffled_eps: np.ndarray, k: int) -> list[int]:
        """k episodes; each next one adds the rarest audio classes not yet held out (ties: shuffled order)."""
        classes = {int(e): set(np.unique(self.audio_label[self.episode_index == e]).tolist()) for e in shuffled_eps}
        n_with = {c: sum(c in cs for cs in classes.values()) for c in set().union(*classes.values())}
        chosen: list[int] = []
        covered: set[int] = set()
        remaining = list(classes)
        while len(chosen) < k:
            best = max(remaining, key=lambda e: sum(1.0 / n_with[c] for c in classes[e] - covered))
            chosen.append(best)
            covered |= classes[best]
            remaining.remove(best)
        return chosen
