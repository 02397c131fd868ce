"""SYNTHETIC TEST DATA ONLY: a 2-D cartoon of the pouring scene, for tests and smoke runs.

It stands in for a simulator dataset where rendering one would be too slow; no result on it says
anything about the real task. Each frame shows a table, a cup, two irrelevant objects (a "camera" box and a
"microphone"), a kettle (an orange bar) held by a performer, and, once the kettle tilts past
`POUR_ANGLE`, a blue stream from its spout. The label is decided by task pixels only:
  noise    - kettle tilted less than POUR_ANGLE, no stream;
  pour in  - stream falls into the cup (it ends at the cup rim);
  pour out - stream misses the cup (it reaches the table).
Humans (skin-coloured striped arm from the top-left) and robots (grey two-link arm with dark joints
from the top) look different, and robots succeed less often (random exploration), so without
Task-Performer Mixup the performer is a shortcut feature, as in the paper.
Per episode the cup position and colour, the clutter, the lighting and the camera (a shift of up to
`camera_jitter` of the frame) change, and every frame has sensor noise, so held-out episodes are
new scenes. Aux images: the same kind of scene with an empty-handed performer waving, no kettle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ucmr_policy.constants import HUMAN, NOISE, POUR_IN, POUR_OUT, ROBOT
from ucmr_policy.encoders.data import EncoderTrainingSet

POUR_ANGLE = math.radians(35.0)
KETTLE = (235, 110, 30)
STREAM = (70, 150, 255)
SKIN, SLEEVE = (225, 175, 140), (60, 90, 170)
ROBOT_GREY, ROBOT_JOINT = (150, 152, 160), (40, 40, 45)
CUP_COLOURS = ((240, 240, 240), (200, 40, 60), (40, 160, 80), (230, 200, 40), (120, 60, 160))


@dataclass
class SyntheticEncoderDataConfig:
    image_size: int = 64
    episodes_per_performer: int = 30
    frames_per_episode: int = 16
    aux_per_performer: int = 120
    human_success_rate: float = 0.5  # demos: half successful, half failed (paper §4.1.4)
    robot_success_rate: float = 0.3  # random exploration pours in less often
    no_pour_rate: float = 0.15  # episodes that never tilt far enough to pour
    pixel_noise: float = 6.0  # std of Gaussian pixel noise (0-255 scale)
    camera_jitter: float = 0.06  # per-episode camera shift, as a fraction of the image size
    seed: int = 0


def _segment_mask(xx, yy, p0, p1, radius):
    """Pixels within `radius` of the segment p0-p1."""
    (x0, y0), (x1, y1) = p0, p1
    dx, dy = x1 - x0, y1 - y0
    t = np.clip(((xx - x0) * dx + (yy - y0) * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
    return (xx - x0 - t * dx) ** 2 + (yy - y0 - t * dy) ** 2 <= radius**2


class _Painter:
    def __init__(self, size: int, rng: np.random.Generator):
        self.s, self.rng = size, rng
        self.yy, self.xx = np.mgrid[0:size, 0:size].astype(np.float32) + 0.5

    def scene(self, cup_x: float, cup_colour, clutter) -> tuple[np.ndarray, dict]:
        s, img = self.s, np.empty((self.s, self.s, 3), np.float32)
        light = self.rng.uniform(0.9, 1.1)  # small illumination change per episode
        table_y = 0.66 * s
        img[:] = np.array([200, 205, 210]) * light
        img[self.yy >= table_y] = np.array([150, 115, 80]) * light
        cam_x, mic_x = clutter
        img[(np.abs(self.xx - cam_x) < 0.07 * s) & (np.abs(self.yy - 0.12 * s) < 0.05 * s)] = (30, 30, 35)
        img[(self.xx - mic_x) ** 2 + (self.yy - 0.6 * s) ** 2 < (0.04 * s) ** 2] = (20, 20, 20)
        cup = dict(x=cup_x, half_w=0.085 * s, top=table_y - 0.2 * s, table_y=table_y)
        img[(np.abs(self.xx - cup_x) < cup["half_w"]) & (self.yy >= cup["top"]) & (self.yy < table_y)] = cup_colour
        return img, cup

    def arm(self, img, performer: int, hand) -> None:
        s, hx, hy = self.s, hand[0], hand[1]
        if performer == HUMAN:
            shoulder = (-0.05 * s, 0.02 * s)
            elbow = ((shoulder[0] + hx) / 2 - 0.02 * s, (shoulder[1] + hy) / 2 + 0.06 * s)
            upper = _segment_mask(self.xx, self.yy, shoulder, elbow, 0.06 * s)
            stripes = (np.floor((self.xx + self.yy) / (0.05 * s)) % 2) == 0
            img[upper & stripes] = SLEEVE
            img[upper & ~stripes] = np.array(SLEEVE) * 0.7
            img[_segment_mask(self.xx, self.yy, elbow, (hx, hy), 0.045 * s)] = SKIN
            img[(self.xx - hx) ** 2 + (self.yy - hy) ** 2 < (0.05 * s) ** 2] = SKIN
        else:
            base = (0.5 * s, -0.02 * s)
            elbow = ((base[0] + hx) / 2 + 0.1 * s, (base[1] + hy) / 2 - 0.02 * s)
            for a, b in ((base, elbow), (elbow, (hx, hy))):
                img[_segment_mask(self.xx, self.yy, a, b, 0.035 * s)] = ROBOT_GREY
            for j in (base, elbow):
                img[(self.xx - j[0]) ** 2 + (self.yy - j[1]) ** 2 < (0.05 * s) ** 2] = ROBOT_JOINT
            for side in (-1, 1):  # gripper fingers
                img[(np.abs(self.xx - hx - side * 0.035 * s) < 0.012 * s) & (np.abs(self.yy - hy) < 0.04 * s)] = (
                    ROBOT_JOINT
                )

    def kettle_and_stream(self, img, hand, angle: float, cup: dict) -> int:
        s, (hx, hy) = self.s, hand
        length = 0.24 * s
        spout = (hx + length * math.cos(angle), hy + length * math.sin(angle))
        img[_segment_mask(self.xx, self.yy, (hx, hy), spout, 0.045 * s)] = KETTLE
        if angle < POUR_ANGLE:
            return NOISE
        into_cup = abs(spout[0] - cup["x"]) < cup["half_w"] - 0.01 * s
        end_y = max(cup["top"], spout[1]) + 0.02 * s if into_cup else cup["table_y"] + 0.03 * s
        img[_segment_mask(self.xx, self.yy, spout, (spout[0], end_y), 0.022 * s)] = STREAM
        return POUR_IN if into_cup else POUR_OUT

    def finish(self, img, noise: float, shift: tuple[int, int] = (0, 0)) -> np.ndarray:
        """Camera shift (edge pixels repeat), sensor noise, uint8."""
        dy, dx = shift
        if dy or dx:
            pad = max(abs(dy), abs(dx))
            img = np.pad(img, ((pad, pad), (pad, pad), (0, 0)), mode="edge")
            img = img[pad + dy : pad + dy + self.s, pad + dx : pad + dx + self.s]
        img = img + self.rng.normal(0.0, noise, img.shape)
        return np.clip(img, 0, 255).astype(np.uint8)

    def camera_shift(self, jitter: float) -> tuple[int, int]:
        r = int(round(jitter * self.s))
        return tuple(int(v) for v in self.rng.integers(-r, r + 1, size=2)) if r else (0, 0)


def make_synthetic_training_set(cfg: SyntheticEncoderDataConfig | None = None) -> EncoderTrainingSet:
    """A seeded EncoderTrainingSet of the cartoon scene (see module docstring)."""
    cfg = cfg or SyntheticEncoderDataConfig()
    rng = np.random.default_rng(cfg.seed)
    s, t_len = cfg.image_size, cfg.frames_per_episode
    paint = _Painter(s, rng)
    images, labels, performers, episodes = [], [], [], []
    length = 0.24 * s
    for ep in range(2 * cfg.episodes_per_performer):
        performer = HUMAN if ep % 2 == 0 else ROBOT
        cup_x = rng.uniform(0.55, 0.8) * s
        cup_colour = CUP_COLOURS[rng.integers(len(CUP_COLOURS))]
        clutter = (rng.uniform(0.7, 0.9) * s, rng.uniform(0.08, 0.25) * s)
        max_angle = math.radians(rng.uniform(10, 30) if rng.random() < cfg.no_pour_rate else rng.uniform(45, 65))
        success = rng.random() < (cfg.human_success_rate if performer == HUMAN else cfg.robot_success_rate)
        hx = cup_x - length * math.cos(math.radians(50))  # spout over the cup while pouring
        if not success:
            hx += rng.choice([-1, 1]) * rng.uniform(0.15, 0.25) * s
        hx = float(np.clip(hx, 0.12 * s, 0.75 * s))
        hy = rng.uniform(0.12, 0.2) * s  # high enough that the spout stays above the rim
        shift = paint.camera_shift(cfg.camera_jitter)
        for t in range(t_len):
            phase = min(1.0, 3.5 * min(t, t_len - 1 - t) / max(t_len - 1, 1))  # up, hold, down
            angle = max_angle * phase
            hand = (hx + rng.normal(0, 0.005 * s), hy + rng.normal(0, 0.005 * s))
            img, cup = paint.scene(cup_x, cup_colour, clutter)
            paint.arm(img, performer, hand)
            labels.append(paint.kettle_and_stream(img, hand, angle, cup))
            images.append(paint.finish(img, cfg.pixel_noise, shift))
            performers.append(performer)
            episodes.append(ep)
    aux, aux_perf = [], []
    for performer in (HUMAN, ROBOT):
        for _ in range(cfg.aux_per_performer):
            img, _ = paint.scene(
                rng.uniform(0.55, 0.8) * s,
                CUP_COLOURS[rng.integers(len(CUP_COLOURS))],
                (rng.uniform(0.7, 0.9) * s, rng.uniform(0.08, 0.25) * s),
            )
            paint.arm(img, performer, (rng.uniform(0.1, 0.8) * s, rng.uniform(0.15, 0.5) * s))
            aux.append(paint.finish(img, cfg.pixel_noise, paint.camera_shift(cfg.camera_jitter)))
            aux_perf.append(performer)
    as64 = lambda x: np.asarray(x, dtype=np.int64)
    return EncoderTrainingSet(
        np.stack(images), as64(labels), as64(performers), as64(episodes), np.stack(aux), as64(aux_perf)
    )
