"""`ucmr-collect`: simulated multimodal datasets, one LeRobot dataset per task (paper §4.1.4).

    ucmr-collect --config_path recipes/configs/data_cpu.yaml
    ucmr-collect --tasks '[water]' --demos 4 --root outputs/datasets/try

Each task's dataset (`<root>/<task>`) holds human demonstrations (successful and failed pours),
robot random-exploration episodes holding the container, and empty-handed waving episodes of both
performers (the auxiliary images of the Task-Performer Mixup), at 20 Hz with the 50 ms audio window
of each frame. Rerunning the same command after any interruption (even `kill -9`) continues where it
stopped: episode k of a kind always uses the same seed, finished episodes are never redone, a half
simulated one leaves no trace (data_tools/store.py). When all episodes are in, the unsupervised
labeler is fitted on the dataset's formants and writes the audio labels (data_tools/finalize.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from data_tools.schema import (
    TASK_STRINGS,
    EpisodeArrays,
    EpisodeRecord,
    SchemaError,
    make_features,
    read_episode_records,
)
from data_tools.store import BackgroundWriter, EpisodeStore, crash_point
from ucmr_policy.audio.labeler import LabelerConfig
from ucmr_policy.constants import (
    CONTINUOUS_EPISODE_TICKS,
    DEFAULT_CUP,
    DEFAULT_IMAGE_SIZE,
    DEFAULT_SAMPLE_RATE,
    EPISODE_KINDS,
    HUMAN,
    OBS_AGENT_POS,
    OBS_AUDIO,
    OBS_PIXELS,
    OUTCOMES,
    PERFORMER_CODES,
    PERFORMER_NAMES,
    PERFORMERS,
    QUANTITATIVE_FRACTIONS,
    ROBOT,
    TASK_NAMES,
)

PAPER_DEMOS = {"water": 100, "quantitative": 30, "sand": 100}  # §4.1.4
SEED_OFFSETS = {"demo": 0, "explore": 100_000, "aux_human": 200_000, "aux_robot": 300_000}


@dataclass
class CollectConfig:
    """What `ucmr-collect` simulates and how it writes it; every problem is named in one error."""

    tasks: list[str] = field(default_factory=lambda: ["water"])
    root: str = "outputs/datasets"  # task t goes to <root>/<t>
    repo_prefix: str = "local/ucmr_"  # repo_id of task t: <repo_prefix><t> (push may rename)
    cup: str = DEFAULT_CUP
    scene: str = "none"  # per-episode scene variation preset (ucmr_policy.envs.variation): none | train | test
    audio_realism: str = "clean"  # what a phone adds to the sound (ucmr_policy.audio.realism presets)
    # Counts. demos=None: the paper's count for the task (water 100, quantitative 30, sand 100).
    demos: int | None = None
    success_fraction: float = 0.5  # §4.1.4: 50 successful, 50 failed
    failure_outcomes: list[str] = field(default_factory=lambda: list(OUTCOMES[1:]))  # every failure
    demo_performer: str = PERFORMER_NAMES[HUMAN]  # imitation from observation: humans demonstrate
    quantitative_fractions: list[float] = field(default_factory=lambda: list(QUANTITATIVE_FRACTIONS))
    max_demo_steps: int = CONTINUOUS_EPISODE_TICKS
    explore_episodes: int = 20  # 20 x 50 frames = the paper's 1,000 robot exploration images
    explore_steps: int = 50
    aux_episodes: int = 10  # empty-handed waving, per performer
    aux_steps: int = 50
    kinds: list[str] = field(default_factory=lambda: list(EPISODE_KINDS))  # which kinds to collect
    # Media.
    image_size: int = DEFAULT_IMAGE_SIZE
    sample_rate: int = DEFAULT_SAMPLE_RATE
    video: bool = True  # False: PNG frames inside the parquet files
    vcodec: str | None = None  # None: LeRobot's default (libsvtav1); h264 is faster to write
    # Process.
    seed: int = 0
    flush_every: int = 10  # episodes journaled before one LeRobot write session
    # Write sessions in a second process, overlapping the simulation (each takes about one core).
    # Off by default: on a busy 2-core machine the writer's own start-up and contention made
    # collection slower (benchmarks/data_speed.py --background-write on); try it on bigger machines.
    background_write: bool = False
    finalize: bool = True  # fit the labeler and write labels once every episode is in
    labeler_path: str | None = None  # apply this fitted labeler instead of fitting one
    labeler: LabelerConfig = field(default_factory=LabelerConfig)
    progress: bool = True

    def __post_init__(self) -> None:
        problems = []
        bad_tasks = [t for t in self.tasks if t not in TASK_NAMES]
        if bad_tasks or not self.tasks:
            problems.append(f"tasks must be a non-empty subset of {TASK_NAMES}, got {self.tasks}")
        bad_kinds = [k for k in self.kinds if k not in EPISODE_KINDS]
        if bad_kinds or not self.kinds:
            problems.append(f"kinds must be a non-empty subset of {EPISODE_KINDS}, got {self.kinds}")
        if not 0.0 <= self.success_fraction <= 1.0:
            problems.append(f"success_fraction must be in [0, 1], got {self.success_fraction}")
        bad_out = [o for o in self.failure_outcomes if o not in OUTCOMES[1:]]
        if bad_out or (self.success_fraction < 1 and not self.failure_outcomes):
            problems.append(
                f"failure_outcomes must be a non-empty subset of {OUTCOMES[1:]}, got {self.failure_outcomes}"
            )
        if self.demo_performer not in PERFORMER_CODES:
            problems.append(f"demo_performer must be one of {PERFORMERS}, got {self.demo_performer!r}")
        for name in ("explore_episodes", "aux_episodes"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0")
        for name in ("explore_steps", "aux_steps", "max_demo_steps", "flush_every"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1")
        from ucmr_policy.envs.variation import SCENE_PRESETS

        if self.scene not in SCENE_PRESETS:
            problems.append(f"scene must be one of {sorted(SCENE_PRESETS)}, got {self.scene!r}")
        from ucmr_policy.audio.realism import REALISM_PRESETS

        if self.audio_realism not in REALISM_PRESETS:
            problems.append(f"audio_realism must be one of {sorted(REALISM_PRESETS)}, got {self.audio_realism!r}")
        if self.demos is not None and self.demos < 0:
            problems.append("demos must be >= 0 (or null for the paper's count)")
        if problems:
            raise SchemaError("invalid collect config:\n  - " + "\n  - ".join(problems))


REALISM_STREAM = 0xA0D10  # second seed word of the realism generator (apart from the episode's own)


@dataclass(frozen=True)
class EpisodeSpec:
    """One planned episode; its key and seed never change, which is what makes resuming exact."""

    key: str
    kind: str
    performer: str
    seed: int
    steps: int
    outcome: str | None = None
    target_fraction: float | None = None


def demo_outcome(k: int, success_fraction: float, failures: list[str]) -> str:
    """Successes and failures interleaved, so any prefix of the plan keeps the configured ratio."""
    successes_up_to = int(np.floor((k + 1) * success_fraction + 1e-9))
    if successes_up_to > int(np.floor(k * success_fraction + 1e-9)):
        return "success"
    failure_rank = k + 1 - successes_up_to - 1
    return failures[failure_rank % len(failures)]


def make_plan(cfg: CollectConfig, task: str) -> list[EpisodeSpec]:
    plan: list[EpisodeSpec] = []
    if "demo" in cfg.kinds:
        n = PAPER_DEMOS[task] if cfg.demos is None else cfg.demos
        for k in range(n):
            plan.append(
                EpisodeSpec(
                    key=f"demo/{k:05d}",
                    kind="demo",
                    performer=cfg.demo_performer,
                    seed=cfg.seed + k,
                    steps=cfg.max_demo_steps,
                    outcome=demo_outcome(k, cfg.success_fraction, cfg.failure_outcomes),
                    target_fraction=(
                        cfg.quantitative_fractions[k % len(cfg.quantitative_fractions)]
                        if task == "quantitative"
                        else None
                    ),
                )
            )
    if "explore" in cfg.kinds:
        plan += [
            EpisodeSpec(
                f"explore/{k:05d}",
                "explore",
                PERFORMER_NAMES[ROBOT],
                cfg.seed + SEED_OFFSETS["explore"] + k,
                cfg.explore_steps,
            )
            for k in range(cfg.explore_episodes)
        ]
    if "aux" in cfg.kinds:
        for k in range(cfg.aux_episodes):
            for performer in PERFORMERS:
                plan.append(
                    EpisodeSpec(
                        f"aux_{performer}/{k:05d}",
                        "aux",
                        performer,
                        cfg.seed + SEED_OFFSETS[f"aux_{performer}"] + k,
                        cfg.aux_steps,
                    )
                )
    return plan


def task_string(task: str, kind: str, material: str, target_fraction: float | None) -> str:
    if kind != "demo":
        return TASK_STRINGS[kind]
    if task == "quantitative" and target_fraction is not None:
        return f"pour {round(100 * target_fraction)}% of a cup of {material}"
    return f"pour {material} into the cup"


def run_episode(env, spec: EpisodeSpec, realism: str = "clean") -> tuple[EpisodeArrays, EpisodeRecord]:
    """Simulate one whole episode in memory; frames pair each observation with the action then sent.
    The episode's sound goes through the `realism` preset's recording chain (seeded by the episode)
    before its formants and resonance are taken (what a microphone would give the listener); the
    simulator's labels stay those of the clean sound."""
    from ucmr_policy.audio.formants import formant_features_batch
    from ucmr_policy.audio.listener import resonance_hz_feature
    from ucmr_policy.audio.realism import realism_preset

    robot = PERFORMER_CODES[spec.performer] == ROBOT
    images, audio, state, actions, gt = [], [], [], [], []

    def record(obs: dict, info: dict, action: np.ndarray) -> None:
        images.append(obs[OBS_PIXELS])
        audio.append(obs[OBS_AUDIO])
        state.append(obs[OBS_AGENT_POS])
        actions.append(action if robot else np.zeros_like(action))  # human demos carry no actions
        gt.append(info["audio_label"])

    info = _drive(env, spec, record)
    t = len(images)
    audio_arr = np.stack(audio).astype(np.float32)
    chain = realism_preset(realism)
    if not chain.is_identity:
        audio_arr = chain.apply_windows(audio_arr, env.sample_rate, np.random.default_rng([spec.seed, REALISM_STREAM]))
    arrays = EpisodeArrays(
        image=np.stack(images),
        audio=audio_arr,
        formants=formant_features_batch(audio_arr, env.sample_rate),
        resonance_hz=resonance_hz_feature(audio_arr, env.sample_rate),
        state=np.stack(state).astype(np.float32),
        action=np.stack(actions).astype(np.float32),
        action_mask=np.full(t, 1.0 if robot else 0.0, np.float32),
        performer=np.full(t, PERFORMER_CODES[spec.performer], np.int64),
        gt_label=np.asarray(gt, np.int64),
        task=task_string(env.task.name, spec.kind, env.material.name, spec.target_fraction),
    )
    return arrays, _episode_record(env, spec, info, t)


def _drive(env, spec: EpisodeSpec, record: Callable[[dict, dict, np.ndarray], None]) -> dict:
    """Play `spec`'s scripted performer from its reset to its end; `record(obs, info, action)` sees each
    frame (its observation and info, and the action then sent) before the step. Returns the last info."""
    obs, info, driver = _start_episode(env, spec)
    for _ in range(spec.steps):
        action = driver.act()
        record(obs, info, action)
        obs, _, terminated, truncated, info = env.step(action)
        if driver.done or terminated or truncated:
            break
    return info


def _start_episode(env, spec: EpisodeSpec):
    """Reset the env for `spec` and make the performer that drives it: (obs, info, driver)."""
    from ucmr_policy.envs.demonstrator import RandomExplorer, ScriptedPourer, WavingPerformer

    options = {"performer": spec.performer, "mode": "wave" if spec.kind == "aux" else "pour"}
    if spec.target_fraction is not None:
        options["target_fraction"] = spec.target_fraction
    obs, info = env.reset(seed=spec.seed, options=options)
    rng = np.random.default_rng(spec.seed)
    if spec.kind == "demo":
        driver = ScriptedPourer(env, rng, outcome=spec.outcome)
    elif spec.kind == "explore":
        driver = RandomExplorer(env, rng)
    else:
        driver = WavingPerformer(env, rng)
    return obs, info, driver


def _episode_record(env, spec: EpisodeSpec, final_info: dict, length: int) -> EpisodeRecord:
    """The sidecar line of a simulated episode; the simulator judges success at its last step."""
    demo = spec.kind == "demo"
    return EpisodeRecord(
        episode_index=-1,
        kind=spec.kind,
        performer=spec.performer,
        length=length,
        key=spec.key,
        source="sim",
        task=env.task.name,
        material=env.material.name,
        cup=env.cup.name,
        outcome=spec.outcome,
        success=bool(final_info["is_success"]) if demo else None,
        target_ml=float(final_info["target_ml"]) if demo else None,
        target_fraction=spec.target_fraction,
        in_target_ml=float(final_info["in_target_ml"]),
        spilled_ml=float(final_info["spilled_ml"]),
        seed=spec.seed,
    )


def _check_plan_matches(root: Path, plan: list[EpisodeSpec]) -> None:
    by_key = {s.key: s for s in plan}
    clashes = []
    for rec in read_episode_records(root):
        spec = by_key.get(rec.key)
        if spec is not None and (
            rec.seed != spec.seed or rec.outcome != spec.outcome or rec.performer != spec.performer
        ):
            clashes.append(
                f"{rec.key}: stored seed={rec.seed} outcome={rec.outcome} performer={rec.performer}, "
                f"plan seed={spec.seed} outcome={spec.outcome} performer={spec.performer}"
            )
    if clashes:
        raise SchemaError(
            f"{root} was collected with another plan (seed, success_fraction or "
            "performer changed); use another root:\n  - " + "\n  - ".join(clashes[:5])
        )


def collect_task(cfg: CollectConfig, task: str) -> dict:
    """Collect (or continue collecting) one task's dataset; returns its finalize report."""
    from data_tools.finalize import finalize_dataset

    root = Path(cfg.root) / task
    repo_id = f"{cfg.repo_prefix}{task}"
    features = make_features(cfg.image_size, cfg.sample_rate, video=cfg.video)
    plan = make_plan(cfg, task)
    store = EpisodeStore(root, repo_id, features, use_videos=cfg.video, vcodec=cfg.vcodec)
    done = store.open()
    _check_plan_matches(root, plan)
    todo = [s for s in plan if s.key not in done]
    frames = _simulate_and_store(cfg, task, store, todo, order=[s.key for s in plan])
    report = {
        "task": task,
        "root": str(root),
        "repo_id": repo_id,
        "new_episodes": len(todo),
        "new_frames": frames,
        "planned_episodes": len(plan),
    }
    if cfg.finalize:
        meta = {"source": "simulator", "collect_config": _config_dict(cfg, task)}
        report["finalize"] = finalize_dataset(
            root, repo_id=repo_id, labeler_path=cfg.labeler_path, labeler_config=cfg.labeler, extra_meta=meta
        )
        crash_point("finalized")
        store.close()
    return report


def _simulate_and_store(
    cfg: CollectConfig, task: str, store: EpisodeStore, todo: list[EpisodeSpec], order: list[str]
) -> int:
    """Simulate `todo`, journal each episode, flush every `flush_every`; returns the frames simulated."""
    env = collection_env(asdict(cfg), task)
    frames = 0
    writer = BackgroundWriter(store, order) if cfg.background_write and todo else None
    try:
        bar = tqdm(todo, desc=f"collect {task}", unit="ep", disable=not cfg.progress)
        for spec in bar:
            arrays, record = run_episode(env, spec, cfg.audio_realism)
            store.journal_episode(arrays, record)
            crash_point("journaled")
            frames += len(arrays)
            bar.set_postfix(frames=frames)
            if store.pending() >= cfg.flush_every:
                if writer is not None:
                    writer.request_flush()  # no-op while the previous session is still writing
                else:
                    store.flush(order)
        if writer is not None:
            writer.drain()
        store.flush(order)
    finally:
        env.close()
        if writer is not None:
            writer.close()
    return frames


def collection_env(collect_config: dict, task: str):
    """The env a collection simulates its episodes in, from its config (as a dict: the dataset's
    meta records it as `collect_config`), so a replay uses the very same env."""
    import ucmr_policy  # noqa: F401  (MUJOCO_GL before mujoco)
    from ucmr_policy.envs.pouring_env import PouringEnv

    c = collect_config
    return PouringEnv(
        task=task,
        performer=PERFORMER_NAMES[HUMAN],
        cup=c["cup"],
        image_size=c["image_size"],
        action_mode="continuous",
        sample_rate=c["sample_rate"],
        max_episode_steps=max(c["max_demo_steps"], c["explore_steps"], c["aux_steps"]),
        scene=c.get("scene", "none"),  # datasets collected before scene variation: the default scene
    )


def replay_pour_states(root: str | Path, record: EpisodeRecord, env=None) -> list:
    """The container pose and volumes at every frame of a simulated episode of the dataset at `root`.

    A simulated episode is a function of its plan entry (seed, performer, outcome) and the
    collection's env, so replaying its scripted performer reproduces it; state t is the one observed
    at frame t, before that frame's action (what ACGD's demo resets start from). The replay's final
    volumes are checked against the record's: a simulator changed since collection is one clear error.
    """
    from data_tools.schema import read_dataset_meta

    meta = read_dataset_meta(root)
    if record.source != "sim" or record.seed is None or "collect_config" not in meta:
        raise ValueError(f"episode {record.key or record.episode_index}: only simulated episodes can be replayed")
    env = env or collection_env(meta["collect_config"], record.task)
    spec = EpisodeSpec(record.key, record.kind, record.performer, record.seed, record.length, record.outcome,
                       record.target_fraction)  # fmt: skip
    states = []
    info = _drive(env, spec, lambda obs, info, action: states.append(env.pour_state()))
    got = (round(info["in_target_ml"], 6), round(info["spilled_ml"], 6))
    want = (round(record.in_target_ml or 0.0, 6), round(record.spilled_ml or 0.0, 6))
    if len(states) != record.length or got != want:
        raise ValueError(
            f"episode {record.key}: the replay ({len(states)} frames, in cup / spilled {got} ml) differs from the "
            f"dataset ({record.length} frames, {want} ml): the simulator changed since the dataset was collected"
        )
    return states


def _config_dict(cfg: CollectConfig, task: str) -> dict:
    """The config as recorded in the dataset's metadata: this task only, the demo count resolved."""
    d = asdict(cfg)
    d["tasks"] = [task]
    d["demos"] = PAPER_DEMOS[task] if cfg.demos is None else cfg.demos
    return d


def collect(cfg: CollectConfig) -> list[dict]:
    return [collect_task(cfg, task) for task in cfg.tasks]


def main(argv: list[str] | None = None) -> int:
    import json

    from data_tools.cli import run_cli

    def body(cfg: CollectConfig) -> None:
        for report in collect(cfg):
            print(json.dumps(_summary(report)))

    return run_cli(CollectConfig, body, argv)


def _summary(report: dict) -> dict:
    fin = report.get("finalize") or {}
    return {
        "task": report["task"],
        "root": report["root"],
        "new_episodes": report["new_episodes"],
        "episodes": fin.get("episodes"),
        "frames": fin.get("frames"),
        "labeler_accuracy": fin.get("labeler_accuracy"),
    }


if __name__ == "__main__":
    raise SystemExit(main())
