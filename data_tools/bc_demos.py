"""`ucmr-bc-demos`: few-shot behaviour-cloning demo datasets (EC^2 appendix C, R3M's BC protocol).

    ucmr-bc-demos --tasks '[drawer-open-v3,button-press-topdown-v3,water]' --demos 25 --horizon 150
    ucmr-bc-demos --tasks '[drawer-open-v3]' --demos 25      # the paper's horizon, 500 steps

One LeRobot dataset per task (`<root>/<task>`). The source follows from the task name:
* a MetaWorld task (`ucmr_policy.fewshot.metaworld_env.METAWORLD_TASKS`): MetaWorld's scripted expert
  drives the env for `horizon` steps (the paper's 500 by default); success is MetaWorld's `success`
  at the final step, what R3M's evaluation scores;
* a pour task (water, sand): the robot performer's `ScriptedPourer` in continuous mode, played by
  `ucmr-collect`'s own episode driver in `ucmr-collect`'s own env, until the pourer is done or after
  `pour_max_ticks` ticks; success is the simulator's judgement at the end.

Each frame holds the camera image, `observation.state` (proprioception: MetaWorld hand xyz and
gripper opening; the UR5's joints and gripper), `action` (the one sent after that frame) and the
task's instruction as LeRobot's `task`. Only successful demos are kept: attempt k is seeded
`seed + k`, attempts go on until `demos` have succeeded (at most `max_attempts`), and the episodes
are in attempt order, so the 5- and 10-demo experiments take the first 5 or 10 episodes.
`meta/ucmr_episodes.jsonl` records each episode's key, seed, success and settings, and
`meta/ucmr_dataset.json` the instruction and how many attempts it took.

Rerunning the same command after any interruption continues where it stopped (the journal and
commit protocol of `data_tools.store`): a journaled demo is never redone, and an attempt before the
last kept one that is not kept is known to have failed, so it is not simulated again. Asking for
more demos later extends the dataset; another horizon, camera, image size or seed is refused.

Measured beside two training jobs on 2 cores: 25 demos of each of drawer-open and
button-press-topdown at 64 px and horizon 150 took 2 min (no failed attempt), 25 water pours 46 s.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from data_tools.schema import (
    BC_DATASET_KIND,
    BCEpisodeArrays,
    DataToolsError,
    EpisodeRecord,
    check_bc_features,
    make_bc_features,
    read_dataset_meta,
    read_episode_records,
    read_journal_record,
    write_dataset_meta,
)
from data_tools.store import EpisodeStore, crash_point
from ucmr_policy.constants import (
    CONTINUOUS_ACTION_NAMES,
    CONTINUOUS_EPISODE_TICKS,
    FPS,
    METAWORLD_ACTION_NAMES,
    METAWORLD_FPS,
    METAWORLD_ROBOT_TYPE,
    METAWORLD_STATE_NAMES,
    OBS_AGENT_POS,
    OBS_PIXELS,
    PERFORMER_NAMES,
    ROBOT,
    ROBOT_TYPE,
    STATE_NAMES,
)
from ucmr_policy.fewshot.metaworld_env import CAMERAS, CPU_SCALE_TASKS, DEFAULT_CAMERA, METAWORLD_TASKS, PAPER_HORIZON

POUR_TASKS = ("water", "sand")  # the quantitative task needs a target fraction per demo: not a BC task here
ROBOT_NAME = PERFORMER_NAMES[ROBOT]
KEY_PREFIX = "demo/"


class BCDemosError(DataToolsError):
    """Bad input to `ucmr-bc-demos`, or demos it cannot produce; the message names every problem."""


@dataclass
class BCDemosConfig:
    """Which demos `ucmr-bc-demos` makes and how it writes them; every problem is named in one error."""

    tasks: list[str] = field(default_factory=lambda: list(CPU_SCALE_TASKS))
    demos: int = 25  # successful demos per task (the paper's largest few-shot set; 5 and 10 are prefixes)
    root: str = "outputs/bc_demos"  # task t goes to <root>/<t>
    repo_prefix: str = "local/ucmr_bc_"  # repo_id of task t: <repo_prefix><t>
    horizon: int = PAPER_HORIZON  # MetaWorld steps per attempt (the paper's 500; CPU scale: 150)
    pour_max_ticks: int = CONTINUOUS_EPISODE_TICKS  # pour attempts end when the pourer is done, at most this
    max_attempts: int | None = None  # per task; None: 2 * demos + 10
    image_size: int = 64
    camera: str = DEFAULT_CAMERA  # MetaWorld only (the pour env has one camera)
    cheap_render: bool = True  # MetaWorld only: shadows, reflections, skybox, multisampling off
    seed: int = 0  # attempt k uses seed + k
    video: bool = True  # False: PNG frames inside the parquet files
    vcodec: str | None = None  # None: LeRobot's default encoder
    flush_every: int = 10  # demos journaled before one LeRobot write session
    progress: bool = True

    def __post_init__(self) -> None:
        problems = []
        known = sorted(METAWORLD_TASKS) + list(POUR_TASKS)
        unknown = [t for t in self.tasks if t not in known]
        if unknown or not self.tasks:
            problems.append(f"unknown task(s) {unknown or self.tasks}: choose from {known}")
        if len(set(self.tasks)) != len(self.tasks):
            problems.append(f"tasks repeat: {self.tasks}")
        if not isinstance(self.demos, int) or self.demos < 1:
            problems.append(f"demos must be an int >= 1, got {self.demos!r}")
        for name in ("horizon", "pour_max_ticks"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                problems.append(f"{name} must be an int >= 1, got {value!r}")
        if self.max_attempts is not None and isinstance(self.demos, int) and self.max_attempts < self.demos:
            problems.append(
                f"{self.demos} demos requested but max_attempts is {self.max_attempts}: "
                "each demo takes at least one attempt"
            )
        if not isinstance(self.image_size, int) or not 16 <= self.image_size <= 512:
            problems.append(f"image_size must be an int in [16, 512], got {self.image_size!r}")
        if self.camera not in CAMERAS:
            problems.append(f"camera must be one of {CAMERAS}, got {self.camera!r}")
        if self.flush_every < 1:
            problems.append("flush_every must be >= 1")
        if problems:
            raise BCDemosError("invalid bc-demos config:\n  - " + "\n  - ".join(problems))

    @property
    def attempts_allowed(self) -> int:
        return self.max_attempts if self.max_attempts is not None else 2 * self.demos + 10


@dataclass
class Attempt:
    """One simulated attempt: its frames, whether it succeeded, and the first frame judged successful."""

    arrays: BCEpisodeArrays
    success: bool
    first_success_step: int | None


class MetaWorldDemos:
    """MetaWorld's scripted expert in `MetaWorldEnv` (the env is built on the first attempt)."""

    source = "metaworld"
    state_names = METAWORLD_STATE_NAMES
    action_names = METAWORLD_ACTION_NAMES
    fps = METAWORLD_FPS
    robot_type = METAWORLD_ROBOT_TYPE

    def __init__(self, cfg: BCDemosConfig, task: str):
        self.cfg, self.task = cfg, task
        self.horizon = cfg.horizon
        self.instruction = METAWORLD_TASKS[task]
        self.settings = {
            "source": self.source,
            "horizon": self.horizon,
            "camera": cfg.camera,
            "cheap_render": cfg.cheap_render,
            "image_size": cfg.image_size,
        }
        self._env = None

    def _environment(self):
        if self._env is None:
            from ucmr_policy.fewshot.metaworld_env import make_metaworld_env

            try:
                self._env = make_metaworld_env(
                    self.task,
                    image_size=self.cfg.image_size,
                    camera=self.cfg.camera,
                    horizon=self.horizon,
                    cheap_render=self.cfg.cheap_render,
                )
            except ImportError as err:
                raise BCDemosError(str(err)) from err
        return self._env

    def environment(self):
        """The env the demos are recorded in: what a BC policy is evaluated in."""
        return self._environment()

    def reset(self, seed: int):
        """(obs, info) of a fresh episode, as a demo attempt starts it."""
        return self._environment().reset(seed=seed)

    def attempt(self, seed: int) -> Attempt:
        env = self._environment()
        obs, info = env.reset(seed=seed)
        images, states, actions = [], [], []
        first = None
        for t in range(self.horizon):
            action = env.expert_action()
            images.append(obs[OBS_PIXELS])
            states.append(obs[OBS_AGENT_POS])
            actions.append(action)
            obs, _, terminated, truncated, info = env.step(action)
            if info["is_success"] and first is None:
                first = t + 1  # steps taken when the env first judged success
            if terminated or truncated:
                break
        arrays = _arrays(images, states, actions, self.instruction)
        return Attempt(arrays, bool(info["is_success"]), first)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()


class PourDemos:
    """The robot's `ScriptedPourer`, driven by `ucmr-collect`'s episode driver in its env."""

    source = "pour"
    state_names = STATE_NAMES
    action_names = CONTINUOUS_ACTION_NAMES
    fps = FPS
    robot_type = ROBOT_TYPE

    def __init__(self, cfg: BCDemosConfig, task: str):
        from data_tools.collect import CollectConfig, task_string
        from ucmr_policy.envs.specs import resolve_task

        self.cfg, self.task = cfg, task
        self.horizon = cfg.pour_max_ticks
        self.instruction = task_string(task, "demo", resolve_task(task).material, None)
        self.collect_config = CollectConfig(
            tasks=[task],
            image_size=cfg.image_size,
            max_demo_steps=self.horizon,
            demo_performer=ROBOT_NAME,
            kinds=["demo"],
            progress=False,
        )
        self.settings = {"source": self.source, "horizon": self.horizon, "image_size": cfg.image_size}
        self._env = None

    def environment(self):
        """The env the demos are recorded in: what a BC policy is evaluated in."""
        from data_tools.collect import collection_env

        if self._env is None:
            self._env = collection_env(asdict(self.collect_config), self.task)
        return self._env

    def reset(self, seed: int):
        """(obs, info) of a fresh episode with the robot pouring, as a demo attempt starts it."""
        return self.environment().reset(seed=seed, options={"performer": ROBOT_NAME, "mode": "pour"})

    def attempt(self, seed: int) -> Attempt:
        from data_tools.collect import EpisodeSpec, _drive

        self.environment()
        images, states, actions, judged = [], [], [], []

        def record(obs: dict, info: dict, action: np.ndarray) -> None:
            images.append(obs[OBS_PIXELS])
            states.append(obs[OBS_AGENT_POS])
            actions.append(action)
            judged.append(bool(info["is_success"]))

        spec = EpisodeSpec(f"bc_attempt/{seed}", "demo", ROBOT_NAME, seed, self.horizon, outcome="success")
        final = _drive(self._env, spec, record)
        judged.append(bool(final["is_success"]))  # judged[i]: after i steps
        first = judged.index(True) if True in judged else None
        return Attempt(_arrays(images, states, actions, self.instruction), bool(final["is_success"]), first)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()


def demo_source(cfg: BCDemosConfig, task: str) -> MetaWorldDemos | PourDemos:
    return MetaWorldDemos(cfg, task) if task in METAWORLD_TASKS else PourDemos(cfg, task)


def _arrays(images, states, actions, instruction: str) -> BCEpisodeArrays:
    return BCEpisodeArrays(
        image=np.stack(images).astype(np.uint8, copy=False),
        state=np.stack(states).astype(np.float32),
        action=np.stack(actions).astype(np.float32),
        task=instruction,
    )


def attempt_key(attempt: int) -> str:
    return f"{KEY_PREFIX}{attempt:05d}"


def attempt_of(key: str) -> int:
    if not key.startswith(KEY_PREFIX) or not key[len(KEY_PREFIX) :].isdigit():
        raise BCDemosError(f"episode key {key!r} is not a bc-demos attempt key ({KEY_PREFIX}NNNNN)")
    return int(key[len(KEY_PREFIX) :])


def _check_settings(store: EpisodeStore, settings: dict, seed: int) -> None:
    """Refuse to extend a dataset (or journal) made with other settings or another seed."""
    records = read_episode_records(store.root)
    records += [read_journal_record(p) for p in sorted(store.journal.glob("*.npz"))]
    clashes = []
    for rec in records:
        want_seed = seed + attempt_of(rec.key)
        stored = {k: rec.extra.get(k) for k in settings}
        if stored != settings or rec.seed != want_seed:
            clashes.append(f"{rec.key}: stored {stored} seed={rec.seed}, this run {settings} seed={want_seed}")
    if clashes:
        raise BCDemosError(
            f"{store.root} was made with other settings; use another root or the same settings:\n  - "
            + "\n  - ".join(clashes[:5])
        )


def make_task_demos(cfg: BCDemosConfig, task: str) -> dict:
    """Make (or continue making) one task's demo dataset; returns a summary."""
    start = time.perf_counter()
    source = demo_source(cfg, task)
    root = Path(cfg.root) / task
    features = make_bc_features(cfg.image_size, source.state_names, source.action_names, video=cfg.video)
    store = EpisodeStore(
        root,
        f"{cfg.repo_prefix}{task}",
        features,
        use_videos=cfg.video,
        vcodec=cfg.vcodec,
        arrays_type=BCEpisodeArrays,
        check_dataset=check_bc_features,
        fps=source.fps,
        robot_type=source.robot_type,
    )
    kept = {attempt_of(key) for key in store.open()}
    _check_settings(store, source.settings, cfg.seed)
    previous = read_dataset_meta(root)
    tried = max(max(kept, default=-1) + 1, int(previous.get("attempts", 0)))  # attempts 0..tried-1 are known
    already = len(kept)
    frames = 0
    bar = tqdm(
        total=cfg.demos, initial=min(already, cfg.demos), desc=f"bc demos {task}", unit="demo", disable=not cfg.progress
    )
    try:
        attempt = tried
        while len(kept) < cfg.demos and attempt < cfg.attempts_allowed:
            result = source.attempt(cfg.seed + attempt)
            tried = attempt = attempt + 1
            bar.set_postfix(attempts=tried)
            if not result.success:
                continue
            record = EpisodeRecord(
                episode_index=-1,
                kind="demo",
                performer=ROBOT_NAME,
                length=len(result.arrays),
                key=attempt_key(attempt - 1),
                source=source.source,
                task=task,
                success=True,
                seed=cfg.seed + attempt - 1,
                extra={**source.settings, "first_success_step": result.first_success_step},
            )
            store.journal_episode(result.arrays, record)
            crash_point("bc_journaled")
            kept.add(attempt - 1)
            frames += len(result.arrays)
            bar.update(1)
            if store.pending() >= cfg.flush_every:
                store.flush()
        store.flush()
    finally:
        bar.close()
        source.close()
    summary = {
        "task": task,
        "root": str(root),
        "instruction": source.instruction,
        "demos": len(kept),
        "new_demos": len(kept) - already,
        "new_frames": frames,
        "attempts": tried,
        "failed_attempts": tried - len(kept),
        "wall_s": round(time.perf_counter() - start, 1),
    }
    if root.exists():
        meta = {
            "kind": BC_DATASET_KIND,
            "task": task,
            "instruction": source.instruction,
            "settings": source.settings,
            "seed": cfg.seed,
            "demos": len(kept),
            "attempts": tried,
            "success": "final step" if source.source == "metaworld" else "the simulator's judgement at the end",
        }
        if meta != previous:  # a complete dataset is only read: callers may share it (one per core)
            write_dataset_meta(root, meta)
    store.close()
    if len(kept) < cfg.demos:
        raise BCDemosError(
            f"only {len(kept)} of {cfg.demos} demos of {task} succeeded in {tried} attempts "
            f"(seeds {cfg.seed}..{cfg.seed + tried - 1}, horizon {source.horizon}); the successful ones are kept: "
            "raise the horizon or max_attempts and rerun"
        )
    return summary


def make_demos(cfg: BCDemosConfig) -> list[dict]:
    return [make_task_demos(cfg, task) for task in cfg.tasks]


def main(argv: list[str] | None = None) -> int:
    import json

    from data_tools.cli import run_cli

    def body(cfg: BCDemosConfig) -> None:
        for summary in make_demos(cfg):
            print(json.dumps(summary))

    return run_cli(BCDemosConfig, body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
