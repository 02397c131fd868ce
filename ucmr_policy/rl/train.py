"""Self-BC PPO training of the UCMR policy with the multimodal reward (paper Alg. 1), resumable.

`method` picks what the learner is given beside PPO (+ Self-BC when enabled), for Table II:
  * "ucmr": the configured multimodal reward (Eq. 4), episodes from the env's normal start;
  * "gaifo": the reward is GAIfO's discriminator on (phi(s), phi(s')) of each step, trained a few
    steps per iteration on that iteration's agent transitions (`ucmr_policy.rewards.gaifo`); the
    configured reward is still computed, for logging only (what it would have paid);
  * "acgd": the configured reward (the paper gives ACGD image representations only: variant "image"),
    and each episode starts where the curriculum says (`ucmr_policy.rl.acgd`): from a state along a
    successful human demo, reset with the steps that moment stands for already taken, or from the
    normal start. Its success signal is its own reward's: the last step's image similarity to the
    demos reaching `curriculum.success_image_sim` (never the simulator's success flag).

One iteration: `rounds_per_iteration` whole-episode rollouts of `env.num_envs` episodes each (every
episode from its own seed, `1_000_000 * (seed + 1) + episode number`), GAE, one PPO update, the steps
offered to the Self-BC pool, a Self-BC phase when the pool is ready, a validation evaluation every
`eval.every_episodes` episodes, and a checkpoint. Because iterations start from explicit seeds and no
env state crosses them, the checkpoint (policy, optimizer, RNG, alpha, pool, history) resumes
*exactly*: a run killed after iteration i and resumed ends with the same weights as one never killed.

Seeds (the ranges of `constants`, docs/protocol.md): training episodes from 1_000_000 up, the
validation curve from `eval.seed_start` (selection seeds for a pilot, the default; monitor seeds for a
result's runs), never report seeds: those are for the final policy, evaluated by the recipes.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ucmr_policy.constants import (
    ACTOR_INPUTS,
    DEFAULT_CUP,
    DEFAULT_SAMPLE_RATE,
    EPISODE_MACRO_STEPS,
    MONITOR_SEEDS,
    SELECTION_SEEDS,
    TASK_NAMES,
    TRAINING_SEEDS,
)
from ucmr_policy.envs.pouring_env import PouringConfig
from ucmr_policy.envs.specs import MATERIALS, resolve_task
from ucmr_policy.envs.start_states import set_start_states
from ucmr_policy.rewards.gaifo import GAIfOConfig, GAIfOReward
from ucmr_policy.rewards.listening import CupGeometry, EpisodeHearing
from ucmr_policy.rewards.multimodal import MultimodalReward, MultimodalRewardConfig, step_formants
from ucmr_policy.rl import checkpoint as ckpt
from ucmr_policy.rl.acgd import Curriculum, CurriculumConfig
from ucmr_policy.rl.evaluate import evaluate, evaluate_without_truth, greedy_actions, random_actions, summarise
from ucmr_policy.rl.ppo import PPOBatch, PPOConfig, annealed_lr, clocked, compute_gae, ppo_update
from ucmr_policy.rl.rollout import EpisodeBatch, collect_episodes, images_of, states_of
from ucmr_policy.rl.self_bc import SelfBCConfig, SelfBCPool

logger = logging.getLogger(__name__)
TRAIN_SEED_BASE = TRAINING_SEEDS.start
WARMUP_SEED_BASE = 900_000  # random-action episodes whose frames set the feature standardisation
VECTOR_KINDS = ("sync", "async")
METHODS = ("ucmr", "gaifo", "acgd")
START_SEED_OFFSET = 7_919  # the curriculum's start sampler: its own stream, apart from the policy's
CHECKPOINT_DIR = "checkpoint"
POLICY_DIR = "policy"  # inside the checkpoint: a LeRobot pretrained-policy folder
METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "train_config.json"
# Fields that may differ on resume: they change how a run is watched or stopped, not what it computes.
RESUME_FREE_FIELDS = ("progress", "tensorboard", "stop_after_iterations", "output_dir")
POLICY_ENCODERS = ("frozen", "simple_cnn")
# A method's own section, recorded (and compared on resume) only for runs of that method.
METHOD_SECTIONS = {"gaifo": "gaifo", "acgd": "curriculum"}
# The reward's fields of the listening audio term, recorded only for runs that use it.
LISTENING_FIELDS = ("audio_term", "listening_target", "pour_out_penalty", "listening_scale")


@dataclass
class PolicyEnvConfig:
    task: str = "water"
    cup: str = DEFAULT_CUP
    image_size: int = 64  # what the env renders; the encoder resizes to its own size
    sample_rate: int = DEFAULT_SAMPLE_RATE
    num_envs: int = 8
    vector: str = "sync"  # "async": one process per env (AsyncVectorEnv, forkserver)
    target_fraction: float | None = None  # quantitative task only

    def env_kwargs(self) -> dict:
        """`PouringEnv` arguments every episode of a run must share, training and evaluation alike (the
        training envs, the floor and ceiling rows)."""
        kwargs = {"cup": self.cup, "image_size": self.image_size, "sample_rate": self.sample_rate}
        if self.target_fraction is not None:
            kwargs["target_fraction"] = self.target_fraction
        return kwargs


@dataclass
class DemoDatasetConfig:
    root: str | None = None  # a ucmr LeRobot dataset holding successful human demonstrations
    repo_id: str | None = None


@dataclass
class ValidationConfig:
    """The validation curve during training: on *selection* seeds for runs that choose something (pilots),
    on *monitor* seeds for a result's runs (their "best during training"); never on report seeds."""

    every_episodes: int = 500
    episodes: int = 50
    seed_start: int = SELECTION_SEEDS.start


@dataclass
class PolicyTrainConfig:
    """Every knob of a policy training run; the defaults are the paper's scale."""

    encoder_path: str | None = None  # a saved UCMR encoder (required)
    dataset: DemoDatasetConfig = field(default_factory=DemoDatasetConfig)
    env: PolicyEnvConfig = field(default_factory=PolicyEnvConfig)
    reward: MultimodalRewardConfig = field(default_factory=MultimodalRewardConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    self_bc: SelfBCConfig = field(default_factory=SelfBCConfig)
    method: str = "ucmr"  # "gaifo" / "acgd": the Table II baselines (see the module docstring)
    gaifo: GAIfOConfig = field(default_factory=GAIfOConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    # What the actor and critic look through: "frozen" (the encoder at encoder_path) or "simple_cnn"
    # (a 3-layer CNN trained end to end with them; the reward still sees through the frozen encoder).
    policy_encoder: str = "frozen"
    # What the actor takes (`UCMRConfig.actor_inputs`): "features" (the paper's) or "features+clock+state".
    actor_inputs: str = "features"
    episodes: int = 10_000  # paper §4.2: 10,000 training episodes
    rounds_per_iteration: int = 2  # episodes per PPO update = env.num_envs * rounds_per_iteration
    max_steps: int = EPISODE_MACRO_STEPS  # paper §4.1.3: at most 10 macro actions
    # Random-action episodes run once before training; the frames they see set the mean / std that
    # standardise the actor's and critic's inputs (0: no standardisation).
    warmup_episodes: int = 16
    eval: ValidationConfig = field(default_factory=ValidationConfig)
    seed: int = 0
    output_dir: str = "outputs/policy"
    progress: bool = True
    tensorboard: bool = True
    stop_after_iterations: int | None = None  # stop (as if killed) after this many iterations of this call

    def __post_init__(self) -> None:
        problems = [*self.ppo.problems(), *self.self_bc.problems(), *self.reward.problems()]
        if self.method not in METHODS:
            problems.append(f"method must be one of {METHODS}, got {self.method!r}")
        if self.method == "gaifo":
            problems += self.gaifo.problems()
            if self.gaifo.episode_steps != self.max_steps:
                problems.append(
                    f"gaifo.episode_steps ({self.gaifo.episode_steps}) must equal max_steps ({self.max_steps})"
                )
        if self.method == "acgd":
            problems += self.curriculum.problems()
        if self.policy_encoder not in POLICY_ENCODERS:
            problems.append(f"policy_encoder must be one of {POLICY_ENCODERS}, got {self.policy_encoder!r}")
        elif self.policy_encoder != "frozen" and self.method == "gaifo":
            problems.append("method gaifo needs policy_encoder frozen (its discriminator reads the policy's features)")
        if self.actor_inputs not in ACTOR_INPUTS:
            problems.append(f"actor_inputs must be one of {ACTOR_INPUTS}, got {self.actor_inputs!r}")
        elif self.actor_inputs != "features" and self.policy_encoder != "frozen":
            problems.append(f"actor_inputs {self.actor_inputs!r} needs policy_encoder frozen")
        if self.env.task not in TASK_NAMES:
            problems.append(f"env.task must be one of {TASK_NAMES}, got {self.env.task!r}")
        if self.env.vector not in VECTOR_KINDS:
            problems.append(f"env.vector must be one of {VECTOR_KINDS}, got {self.env.vector!r}")
        if self.env.num_envs < 1:
            problems.append(f"env.num_envs must be >= 1, got {self.env.num_envs}")
        if self.warmup_episodes < 0:
            problems.append(f"warmup_episodes must be >= 0, got {self.warmup_episodes}")
        for name in ("episodes", "rounds_per_iteration", "max_steps"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.eval.every_episodes < 1 or self.eval.episodes < 0:
            problems.append("eval.every_episodes must be >= 1 and eval.episodes >= 0")
        elif self.eval.episodes and not any(
            r.holds(self.eval.seed_start, self.eval.episodes) for r in (SELECTION_SEEDS, MONITOR_SEEDS)
        ):
            problems.append(
                f"eval seeds {self.eval.seed_start}+{self.eval.episodes} must lie in {SELECTION_SEEDS!r} or "
                f"{MONITOR_SEEDS!r} (docs/protocol.md: report seeds are for a result's final policy only)"
            )
        if self.reward.episode_steps != self.max_steps:
            problems.append(
                f"reward.episode_steps ({self.reward.episode_steps}) must equal max_steps ({self.max_steps})"
            )
        if self.episodes % self.episodes_per_iteration:
            problems.append(
                f"episodes ({self.episodes}) must be a multiple of env.num_envs * rounds_per_iteration "
                f"({self.episodes_per_iteration})"
            )
        if problems:
            raise ValueError("invalid policy training config: " + "; ".join(problems))

    @property
    def episodes_per_iteration(self) -> int:
        return self.env.num_envs * self.rounds_per_iteration

    def computing_fields(self) -> dict:
        d = dataclasses.asdict(self)
        offset, tilt_deg = PouringConfig().macro_start(MATERIALS[resolve_task(self.env.task).material])
        d["env"]["start_offset_m"], d["env"]["start_tilt_deg"] = list(offset), tilt_deg
        for name in RESUME_FREE_FIELDS:
            d.pop(name)
        for method, section in METHOD_SECTIONS.items():
            if self.method != method:
                d.pop(section)
        if self.reward.audio_term == "formants":  # Eq. 4's runs record (and resume on) what they always did
            for name in LISTENING_FIELDS:
                d["reward"].pop(name)
        return d


STEP_FIELDS = (
    "features",
    "next_features",
    "actions",
    "logprobs",
    "values",
    "rewards",
    "dones",
    "elapsed",
)  # (T, N) each


def _cat_rollouts(parts: list[EpisodeBatch]) -> EpisodeBatch:
    def cat(name):
        return torch.cat([getattr(p, name) for p in parts], dim=1)

    return EpisodeBatch(
        **{k: cat(k) for k in STEP_FIELDS},
        valid=cat("valid"),
        parts={k: torch.cat([p.parts[k] for p in parts], dim=1) for k in parts[0].parts},
    )


def _pad_steps(batch: EpisodeBatch, steps: int) -> EpisodeBatch:
    """Pad a rollout that ended early to `steps` rows (masked), so rounds can be concatenated."""
    extra = steps - batch.valid.shape[0]
    if extra == 0:
        return batch

    def pad(x):
        return torch.cat([x, torch.zeros((extra, *x.shape[1:]), dtype=x.dtype)])

    return EpisodeBatch(
        **{k: pad(getattr(batch, k)) for k in STEP_FIELDS},
        valid=pad(batch.valid),
        parts={k: pad(v) for k, v in batch.parts.items()},
    )


class PolicyTrainer:
    """Alg. 1 around a `UCMRPolicy`, a `MultimodalReward` and a vector-env factory."""

    def __init__(
        self,
        cfg: PolicyTrainConfig,
        policy,
        reward: MultimodalReward,
        make_envs: Callable[[], object],
        gaifo: GAIfOReward | None = None,
        demo_states: list[list] | None = None,
        reward_encoder: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ):
        """`gaifo` (method "gaifo") is the discriminator reward; `demo_states` (method "acgd") the
        `PourState` of every frame of each successful demo, where the curriculum's starts come from
        (the envs must then be `StartStateWrapper`s); `reward_encoder` the frozen encoder the reward
        sees through when the policy trains its own (`policy_encoder` "simple_cnn")."""
        if (cfg.policy_encoder != "frozen") != (reward_encoder is not None):
            raise ValueError("a reward encoder goes with a policy that trains its own encoder, and only with it")
        if reward_encoder is None and reward.feature_dim != policy.config.encoder_feature_dim:
            raise ValueError(
                f"the reward's demo features are {reward.feature_dim}-d but the policy's encoder gives "
                f"{policy.config.encoder_feature_dim}-d"
            )
        if (cfg.method == "gaifo") != (gaifo is not None):
            raise ValueError(f"method {cfg.method!r}: a GAIfO reward goes with method 'gaifo' and only with it")
        if (cfg.method == "acgd") != bool(demo_states):
            raise ValueError(f"method {cfg.method!r}: demo start states go with method 'acgd' and only with it")
        self.cfg, self.policy, self.reward, self.make_envs = cfg, policy, reward, make_envs
        self.gaifo, self.demo_states, self.reward_encoder = gaifo, demo_states, reward_encoder
        self.curriculum = Curriculum(cfg.curriculum) if cfg.method == "acgd" else None
        self.start_rng = np.random.default_rng(cfg.seed + START_SEED_OFFSET)
        self.out = Path(cfg.output_dir)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.optimizer = torch.optim.Adam(policy.get_optim_params(), lr=cfg.ppo.lr, eps=cfg.ppo.adam_eps)
        # The pool holds what the actor takes: features [+ clock + joints], or (end to end) the pixels
        self.pool = SelfBCPool(cfg.self_bc, policy.input_dim)
        self.iteration, self.episodes_done = 0, 0
        self.history: list[dict] = []  # validation success over training: the learning curve

    # -- the loop ------------------------------------------------------------------------------
    def run(self) -> dict:
        self._prepare_output()
        envs = self.make_envs()
        writer = self._writer()
        total_iters = self.cfg.episodes // self.cfg.episodes_per_iteration
        bar = tqdm(total=self.cfg.episodes, initial=self.episodes_done, disable=not self.cfg.progress, desc="episodes")
        done_this_call = 0
        try:
            if self.iteration == 0 and self.cfg.warmup_episodes:
                self.policy.set_feature_stats(self.warmup_features(envs))
            while self.iteration < total_iters:
                if self.cfg.stop_after_iterations is not None and done_this_call >= self.cfg.stop_after_iterations:
                    break
                stats = self.iterate(envs)
                done_this_call += 1
                self._log(stats, writer)
                self.save_checkpoint()
                bar.update(self.cfg.episodes_per_iteration)
                bar.set_postfix(reward=f"{stats['reward_mean']:.3f}", val=self._last_val())
        finally:
            bar.close()
            envs.close()
            if writer is not None:
                writer.close()
        return {"iteration": self.iteration, "episodes": self.episodes_done, "history": self.history}

    def iterate(self, envs) -> dict:
        cfg, t0 = self.cfg, time.perf_counter()
        rounds, starts = [], []
        for r in range(cfg.rounds_per_iteration):
            first = TRAIN_SEED_BASE * (cfg.seed + 1) + self.episodes_done + r * cfg.env.num_envs
            seeds = list(range(first, first + cfg.env.num_envs))
            start_steps, from_demo = self._curriculum_starts(envs)
            rounds.append(
                collect_episodes(
                    envs,
                    self.policy,
                    self._rollout_reward(),
                    seeds,
                    cfg.max_steps,
                    self.generator,
                    start_steps,
                    self._reward_features if self.reward_encoder is not None else None,
                )  # fmt: skip
            )
            starts.append(from_demo)
        batch = _cat_rollouts([_pad_steps(b, cfg.max_steps) for b in rounds])
        rollout_s = time.perf_counter() - t0
        method_stats = {}
        if self.gaifo is not None:
            # Rewarded by the discriminator as it stood during the rollout, then trained on it.
            t, n = batch.valid.shape
            before_after = self.policy.encoder_part(batch.features.flatten(0, 1)), batch.next_features.flatten(0, 1)
            batch.rewards = self.gaifo.reward(*before_after).view(t, n)
            method_stats.update(
                self.gaifo.update(self.policy.encoder_part(batch.flat("features")), batch.flat("next_features"))
            )
        if self.curriculum is not None:
            method_stats.update(self._record_outcomes(batch, np.concatenate(starts)))

        rewards = batch.rewards * batch.valid
        values = batch.values * batch.valid
        adv, ret = compute_gae(
            rewards, values, batch.dones, torch.zeros(batch.num_episodes), cfg.ppo.gamma, cfg.ppo.gae_lambda
        )
        ppo_batch = PPOBatch(
            features=batch.flat("features"),
            actions=batch.flat("actions"),
            logprobs=batch.flat("logprobs"),
            values=batch.flat("values"),
            advantages=adv[batch.valid],
            returns=ret[batch.valid],
            critic_inputs=clocked(batch.flat("features"), batch.flat("elapsed")),
        )
        self.policy.train()
        lr = annealed_lr(cfg.ppo, self.iteration, cfg.episodes // cfg.episodes_per_iteration)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        stats = ppo_update(self.policy.actor, self.policy.critic, self.optimizer, ppo_batch, cfg.ppo, self.generator)
        admitted = self.pool.offer(
            ppo_batch.features, ppo_batch.actions, batch.flat("rewards").numpy(), batch.episode_ids(self.episodes_done)
        )
        before = self.episodes_done
        self.episodes_done += batch.num_episodes
        self.iteration += 1
        if self.pool.ready(self.episodes_done):
            stats.update(self.pool.train(self.policy.actor, self.generator))
        if self.curriculum is not None:
            method_stats["difficulty"] = self.curriculum.update()
        self.policy.eval()
        stats.update(method_stats)
        stats.update(
            episodes=self.episodes_done,
            env_steps=int(batch.valid.sum()),
            reward_mean=float(batch.flat("rewards").mean()),
            return_mean=float(batch.episode_returns().mean()),
            alpha=self.pool.alpha.mean,
            pool_admitted=admitted,
            pool_size=len(self.pool),
            rollout_s=rollout_s,
            iteration_s=time.perf_counter() - t0,
            lr=self.optimizer.param_groups[0]["lr"],
            **{f"{k}_mean": float(v[batch.valid].mean()) for k, v in batch.parts.items()},
        )
        if cfg.eval.episodes and (before // cfg.eval.every_episodes != self.episodes_done // cfg.eval.every_episodes):
            stats.update(self.validate(envs))
        return stats

    def _curriculum_starts(self, envs) -> tuple[np.ndarray | None, np.ndarray]:
        """ACGD: per env a demo state (and the steps it stands for) or the normal start; else all normal."""
        n, k_max = self.cfg.env.num_envs, self.cfg.max_steps
        if self.curriculum is None:
            return None, np.zeros(n, bool)
        states, steps = [], []
        for _ in range(n):
            fraction = self.curriculum.sample_start(self.start_rng)
            if fraction is None:
                states.append(None)
                steps.append(0)
                continue
            demo = self.demo_states[int(self.start_rng.integers(len(self.demo_states)))]
            states.append(demo[int(round(fraction * (len(demo) - 1)))])
            steps.append(min(int(round(fraction * k_max)), k_max - 1))
        set_start_states(envs, states, steps)
        return np.asarray(steps), np.asarray([s is not None for s in states])

    def _record_outcomes(self, batch: EpisodeBatch, from_demo: np.ndarray) -> dict:
        """ACGD's success signal, from its own reward: the last step's image similarity to the demos."""
        last = (batch.dones > 0).float().argmax(0)  # the step each episode ended on
        sims = batch.parts["image_sim"][last, torch.arange(batch.num_episodes)].numpy()
        success = sims >= self.cfg.curriculum.success_image_sim
        for demo, ok in zip(from_demo, success, strict=True):
            self.curriculum.record(bool(demo), bool(ok))
        return {
            "demo_start_share": float(from_demo.mean()),
            "own_success_demo_starts": float(success[from_demo].mean()) if from_demo.any() else float("nan"),
            "own_success_normal_starts": float(success[~from_demo].mean()) if (~from_demo).any() else float("nan"),
        }

    def warmup_features(self, envs) -> torch.Tensor:
        """What the standardiser sees, for every frame of `warmup_episodes` uniformly random episodes: the
        actor's inputs (features [+ clock + joints]), or (end to end) the encoder's features of the pixels."""
        frames = []

        def act(obs, t):
            images = images_of(obs)
            if self.policy.config.train_encoder:
                frames.append(self.policy.features(images))
            else:
                frames.append(self.policy.observe(images, states_of(obs), torch.tensor(t / self.cfg.max_steps)))
            return random_act(obs, t)

        random_act = random_actions(envs, WARMUP_SEED_BASE)
        seeds = list(range(WARMUP_SEED_BASE, WARMUP_SEED_BASE + self.cfg.warmup_episodes))
        evaluate_without_truth(envs, act, seeds, self.cfg.max_steps)
        return torch.cat(frames)

    @torch.no_grad()
    def _reward_features(self, images: torch.Tensor) -> torch.Tensor:
        return self.reward_encoder(images)

    def _reward(self, features: torch.Tensor, audio: np.ndarray, step: np.ndarray):
        return self.reward(features, step_formants(audio, self.cfg.env.sample_rate), step)

    def _rollout_reward(self):
        """The reward function of one rollout. With the listening audio term: a fresh listener per env,
        which hears that env's episode step by step (each env plays one episode per rollout, and the
        rollout calls the reward in step order on one worker), with the cup the task names."""
        if self.cfg.reward.audio_term != "listening":
            return self._reward
        env = self.cfg.env
        hearing = EpisodeHearing(env.num_envs, env.sample_rate, CupGeometry.of(env.cup))

        def reward(features: torch.Tensor, audio: np.ndarray, step: np.ndarray):
            return self.reward(features, None, step, heard=hearing.hear(audio))

        return reward

    def validate(self, envs) -> dict:
        seeds = list(range(self.cfg.eval.seed_start, self.cfg.eval.seed_start + self.cfg.eval.episodes))
        greedy = greedy_actions(self.policy, envs, self.cfg.max_steps)
        summary = summarise(evaluate(envs, greedy, seeds, self.cfg.max_steps))
        # "episodes" is the training episodes so far (the x of the curve), not the evaluation's count
        self.history.append({**summary, "eval_episodes": summary["episodes"], "episodes": self.episodes_done})
        return {f"val_{k}": v for k, v in summary.items() if k != "episodes"}

    def _last_val(self) -> str:
        return f"{self.history[-1]['success_rate']:.2f}" if self.history else "-"

    # -- output, logs, checkpoints ---------------------------------------------------------------
    def _prepare_output(self) -> None:
        """Refuse to resume a run made with another config; otherwise load its checkpoint if any."""
        self.out.mkdir(parents=True, exist_ok=True)
        cfg_path = self.out / CONFIG_FILE
        now = json.loads(json.dumps(self.cfg.computing_fields(), default=str))
        if cfg_path.exists():
            before = json.loads(cfg_path.read_text())
            changed = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
            if changed:
                raise ValueError(
                    f"{self.out} holds a run with another config (differs in {changed}); "
                    "use a new output_dir or the original config"
                )
            if (self.out / CHECKPOINT_DIR).exists():
                self.load_checkpoint()
        else:
            cfg_path.write_text(json.dumps(now, indent=1, sort_keys=True))

    def _writer(self):
        if not self.cfg.tensorboard:
            return None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional: metrics.jsonl has the same numbers
            logger.warning("tensorboard is not installed; logging to metrics.jsonl only")
            return None
        return SummaryWriter(str(self.out / "tensorboard"), purge_step=self.episodes_done)

    def _log(self, stats: dict, writer) -> None:
        with open(self.out / METRICS_FILE, "a") as fh:
            fh.write(json.dumps({"iteration": self.iteration, **stats}) + "\n")
        if writer is not None:
            for k, v in stats.items():
                if isinstance(v, (int, float)) and np.isfinite(v):
                    writer.add_scalar(k, v, self.episodes_done)

    def save_checkpoint(self) -> None:
        opt_tensors, opt_scalars = ckpt.optimizer_to_state(self.optimizer, "optimizer")
        tensors = {
            **{f"policy.{k}": v for k, v in self.policy.state_dict().items()},
            **opt_tensors,
            **self.pool.state_tensors(),
            "generator": ckpt.generator_state(self.generator),
        }
        scalars = {}
        if self.gaifo is not None:
            disc_tensors, scalars["gaifo_optimizer"] = ckpt.optimizer_to_state(self.gaifo.optimizer, "gaifo_optimizer")
            tensors.update(disc_tensors)
            tensors.update({f"gaifo.{k}": v for k, v in self.gaifo.discriminator.state_dict().items()})
            tensors["gaifo_generator"] = ckpt.generator_state(self.gaifo.generator)
        if self.curriculum is not None:
            scalars["curriculum"] = self.curriculum.state_dict()
            scalars["start_rng"] = self.start_rng.bit_generator.state
        scalars |= {
            "iteration": self.iteration,
            "episodes_done": self.episodes_done,
            "optimizer": opt_scalars,
            "self_bc": self.pool.state_scalars(),
            "history": self.history,
        }
        ckpt.save_state(self.out / CHECKPOINT_DIR, tensors, scalars, extra=self._save_policy_folder)

    def _save_policy_folder(self, directory: Path) -> None:
        self.policy.save_folder(directory / POLICY_DIR)

    def load_checkpoint(self) -> None:
        tensors, scalars = ckpt.load_state(self.out / CHECKPOINT_DIR)
        policy_sd = {k[len("policy.") :]: v for k, v in tensors.items() if k.startswith("policy.")}
        self.policy.load_state_dict(policy_sd, strict=True)
        ckpt.optimizer_from_state(self.optimizer, tensors, scalars["optimizer"], "optimizer")
        self.pool.load_state(tensors, scalars["self_bc"])
        ckpt.restore_generator(self.generator, tensors["generator"])
        self.iteration, self.episodes_done = int(scalars["iteration"]), int(scalars["episodes_done"])
        self.history = list(scalars["history"])
        if self.gaifo is not None:
            disc = {k[len("gaifo.") :]: v for k, v in tensors.items() if k.startswith("gaifo.")}
            self.gaifo.discriminator.load_state_dict(disc, strict=True)
            ckpt.optimizer_from_state(self.gaifo.optimizer, tensors, scalars["gaifo_optimizer"], "gaifo_optimizer")
            ckpt.restore_generator(self.gaifo.generator, tensors["gaifo_generator"])
        if self.curriculum is not None:
            self.curriculum.load_state_dict(scalars["curriculum"])
            self.start_rng.bit_generator.state = scalars["start_rng"]
        logger.info("resumed %s at iteration %d (%d episodes)", self.out, self.iteration, self.episodes_done)
