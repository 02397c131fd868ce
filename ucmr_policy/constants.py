"""The project's contract constants: one definition each, imported by every consumer.

In the spirit of `lerobot.utils.constants`: timing, sizes, codes and names that the simulator, the
audio, the datasets, the encoders and the policies must agree on. Nothing here imports another
project module, so anything may import it. Physical constants and laws live in `physics.py`.
"""

from __future__ import annotations

# --- timing (paper §4.1.4: images at 20 Hz, one 50 ms audio window per image) -------------------
FPS = 20
TICK_S = 1.0 / FPS  # one control tick = one frame = one audio window
WINDOW_S = TICK_S
DEFAULT_SAMPLE_RATE = 48_000
MACRO_DURATION_S = 1.0  # paper §4.1.2: a discrete action is held for 1 s ...
EPISODE_MACRO_STEPS = 10  # ... and an episode is 10 of them (paper §4.1.3)
CONTINUOUS_EPISODE_TICKS = 300  # continuous mode: 15 s of 50 ms ticks


def window_samples(sample_rate: int) -> int:
    """Samples in one audio window (2400 at 48 kHz)."""
    return int(round(WINDOW_S * sample_rate))


# --- seed ranges (docs/protocol.md) -------------------------------------------------------------
class SeedRange:
    """A named half-open range of env reset seeds, [start, stop) (stop None: unbounded)."""

    def __init__(self, name: str, start: int, stop: int | None):
        self.name, self.start, self.stop = name, int(start), stop

    def __contains__(self, seed: int) -> bool:
        return seed >= self.start and (self.stop is None or seed < self.stop)

    def holds(self, first: int, count: int) -> bool:
        """Whether seeds first .. first + count - 1 all lie in the range."""
        return count >= 1 and first in self and (first + count - 1) in self

    def __repr__(self) -> str:
        return f"{self.name} [{self.start}, {'...' if self.stop is None else self.stop})"


# Training episodes: 1,000,000 x (run seed + 1) + episode number (`rl.train`), never below 1,000,000.
TRAINING_SEEDS = SeedRange("training", 1_000_000, None)
SELECTION_SEEDS = SeedRange("selection", 500_000, 600_000)  # every choice is made on these
MONITOR_SEEDS = SeedRange("monitor", 600_000, 700_000)  # "best during training" of a result run; no choice
REPORT_SEEDS = SeedRange("report", 800_000, 900_000)  # a committed result's final policy, looked at once
RETIRED_SEEDS = SeedRange("retired", 1000, 1100)  # the former test seeds: looked at too often to report on
EVAL_SPLITS = {r.name: r for r in (SELECTION_SEEDS, MONITOR_SEEDS, REPORT_SEEDS)}

# --- sizes --------------------------------------------------------------------------------------
DEFAULT_IMAGE_SIZE = 96
STATE_DIM = 7  # UR5: 6 joints + gripper opening; human arm: 7 joints
STATE_NAMES = tuple(f"joint_{i}" for i in range(STATE_DIM))
# What the UCMR policy's actor takes: the paper's image features alone (§4.1.3), or with what a real
# robot also knows, the elapsed fraction of the episode and its joint positions.
ACTOR_INPUTS = ("features", "features+clock+state")
# Discrete macro actions (paper §4.1.2: a six-way action); "x" points from the start towards the cup.
MACRO_ACTIONS = ("+x", "-x", "+z", "-z", "+tilt", "-tilt")
N_MACRO_ACTIONS = len(MACRO_ACTIONS)
CONTINUOUS_ACTION_NAMES = ("dx", "dy", "dz", "dtilt")  # end-effector velocity, fractions of max speed
CONTINUOUS_ACTION_DIM = len(CONTINUOUS_ACTION_NAMES)
ACTION_MODES = ("discrete", "discrete_onehot", "continuous")
ENCODER_FEATURE_DIM = 512  # UCMR's representation (paper §4.1.3: the actor's input is 512-d)

# --- performers, tasks, cups, outcomes ----------------------------------------------------------
HUMAN, ROBOT = 0, 1  # performer codes in datasets and encoders
PERFORMER_CODES = {"human": HUMAN, "robot": ROBOT}
PERFORMER_NAMES = {code: name for name, code in PERFORMER_CODES.items()}
PERFORMERS = tuple(PERFORMER_CODES)  # ("human", "robot")
TASK_NAMES = ("water", "quantitative", "sand")
MATERIAL_NAMES = ("water", "sand")
QUANTITATIVE_FRACTIONS = (0.1, 0.5, 1.0)  # paper §4.4: 10 / 50 / 100 % of the 200 ml cup
DEFAULT_CUP = "white_200ml"  # the paper's training cup
CUP_NAMES = ("white_200ml", "blue_tall", "green_wide")
OUTCOMES = ("success", "spill", "overpour")  # what a scripted demonstrator is asked to do
EPISODE_KINDS = ("demo", "explore", "aux")  # demonstration, random exploration, empty-handed waving

# --- audio categories (paper §3.1) --------------------------------------------------------------
NOISE, POUR_IN, POUR_OUT = 0, 1, 2
LABEL_NAMES = ("noise", "pour_in", "pour_out")
NUM_CLASSES = len(LABEL_NAMES)

# --- gymnasium observation keys and their LeRobot dataset features ------------------------------
OBS_PIXELS = "pixels"
OBS_AUDIO = "audio"
OBS_AGENT_POS = "agent_pos"

IMAGE_KEY = "observation.image"
AUDIO_KEY = "observation.audio"
FORMANTS_KEY = "observation.formants"
RESONANCE_KEY = "observation.resonance_hz"  # the listener's air-column resonance per window (0: none heard)
LABEL_KEY = "observation.audio_label"
PERFORMER_KEY = "observation.performer"
STATE_KEY = "observation.state"
MASK_KEY = "observation.action_mask"
ACTION_KEY = "action"
GT_LABEL_KEY = "gt_audio_label"  # top level on purpose: evaluation only, never a policy input

# --- the simulator's truth: info keys for evaluation only (no reward, labeler or policy reads them)
TRUTH_INFO_KEYS = (
    "in_target_ml",
    "spilled_ml",
    "remaining_ml",
    "audio_label",
    "audio_label_name",
    "is_success",
    "flow_ml_s",
)

# --- dataset meta files ---------------------------------------------------------------------------
EPISODES_FILE = "meta/ucmr_episodes.jsonl"
LABELER_FILE = "meta/ucmr_labeler.json"
DATASET_FILE = "meta/ucmr_dataset.json"
ROBOT_TYPE = "ucmr_pouring"  # aggregate_datasets requires equal robot_type: one for all our datasets

# --- gymnasium ids ----------------------------------------------------------------------------------
ENV_NAMESPACE = "ucmr_policy"
ENV_TASKS = {"PourWater-v0": "water", "PourQuantitative-v0": "quantitative", "PourSand-v0": "sand"}

# --- MetaWorld (the EC^2 / R3M few-shot BC tasks; ucmr_policy.fewshot.metaworld_env) -----------------
# Proprioception = the first 4 entries of MetaWorld's 39-d state: hand xyz and the gripper opening
# (finger distance / 0.1 m, clipped to [0, 1]); the action is the Sawyer's 4-d mocap command.
METAWORLD_STATE_NAMES = ("hand_x", "hand_y", "hand_z", "gripper_opening")
METAWORLD_STATE_DIM = len(METAWORLD_STATE_NAMES)
METAWORLD_ACTION_NAMES = ("dx", "dy", "dz", "grip_effort")
METAWORLD_FPS = 80  # frame_skip 5 x 2.5 ms MuJoCo steps (metaworld's render_fps)
METAWORLD_ROBOT_TYPE = "metaworld_sawyer"
