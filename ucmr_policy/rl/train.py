"""Self-BC PPO training of the UCMR policy with the multimodal reward (paper Alg. 1), resumable.

One iteration: `rounds_per_iteration` whole-episode rollouts of `env.num_envs` episodes each (every
episode from its own seed, `1_000_000 * (seed + 1) + episode number`), GAE, one PPO update, the steps
offered to the Self-BC pool, a Self-BC phase when the pool is ready, a validation evaluation every
`eval.every_episodes` episodes, and a checkpoint. Because iterations start from explicit seeds and no
env state crosses them, the checkpoint (policy, optimizer, RNG, alpha, pool, history) resumes
*exactly*: a run killed after iteration i and resumed ends with the same weights as one never killed.

Seeds: training episodes from 1_000_000 up, validation episodes from `eval.seed_start` (500_000),
and the final test from 1000 (what `lerobot-eval --seed` defaults to): three disjoint sets.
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

from ucmr_policy.constants import DEFAULT_CUP, DEFAULT_SAMPLE_RATE, EPISODE_MACRO_STEPS, TASK_NAMES
from ucmr_policy.rewards.multimodal import MultimodalReward, MultimodalRewardConfig, step_formants
from ucmr_policy.rl import checkpoint as ckpt
from ucmr_policy.rl.evaluate import evaluate, evaluate_without_truth, greedy_actions, random_actions, summarise
from ucmr_policy.rl.ppo import PPOBatch, PPOConfig, annealed_lr, clocked, compute_gae, ppo_update
from ucmr_policy.rl.rollout import EpisodeBatch, collect_episodes, images_of
from ucmr_policy.rl.self_bc import SelfBCConfig, SelfBCPool

logger = logging.getLogger(__name__)
TRAIN_SEED_BASE = 1_000_000
WARMUP_SEED_BASE = 900_000  # random-action episodes whose frames set the feature standardisation
VECTOR_KINDS = ("sync", "async")
CHECKPOINT_DIR = "checkpoint"
POLICY_DIR = "policy"  # inside the checkpoint: a LeRobot pretrained-policy folder
METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "train_config.json"
# Fields that may differ on resume: they change how a run is watched or stopped, not what it computes.
RESUME_FREE_FIELDS = ("progress", "tensorboard", "stop_after_iterations", "output_dir")
# Fields added after runs were saved, with the value that means what those runs did: a run saved
# without the field resumes under that value (and is refused under another).
ADDED_FIELDS = {("ppo", "anneal_lr"): False}


@dataclass
class PolicyEnvConfig:
    task: str = "water"
    cup: str = DEFAULT_CUP
    image_size: int = 64  # what the env renders; the encoder resizes to its own size
    sample_rate: int = DEFAULT_SAMPLE_RATE
    num_envs: int = 8
    vector: str = "sync"  # "async": one process per env (AsyncVectorEnv, forkserver)
    target_fraction: float | None = None  # quantitative task only


@dataclass
class DemoDatasetConfig:
    root: str | None = None  # a ucmr LeRobot dataset holding successful human demonstrations
    repo_id: str | None = None


@dataclass
class ValidationConfig:
    every_episodes: int = 500
    episodes: int = 50
    seed_start: int = 500_000


@dataclass
class PolicyTrainConfig:
    """Every knob of a policy training run; the defaults are the paper's scale."""

    encoder_path: str | None = None  # a saved UCMR encoder (required)
    dataset: DemoDatasetConfig = field(default_factory=DemoDatasetConfig)
    env: PolicyEnvConfig = field(default_factory=PolicyEnvConfig)
    reward: MultimodalRewardConfig = field(default_factory=MultimodalRewardConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    self_bc: SelfBCConfig = field(default_factory=SelfBCConfig)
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
        for name in RESUME_FREE_FIELDS:
            d.pop(name)
        return d


STEP_FIELDS = ("features", "actions", "logprobs", "values", "rewards", "dones", "elapsed")  # (T, N) each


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

    def __init__(self, cfg: PolicyTrainConfig, policy, reward: MultimodalReward, make_envs: Callable[[], object]):
        if reward.feature_dim != policy.config.encoder_feature_dim:
            raise ValueError(
                f"the reward's demo features are {reward.feature_dim}-d but the policy's encoder gives "
                f"{policy.config.encoder_feature_dim}-d"
            )
        self.cfg, self.policy, self.reward, self.make_envs = cfg, policy, reward, make_envs
        self.out = Path(cfg.output_dir)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.optimizer = torch.optim.Adam(policy.get_optim_params(), lr=cfg.ppo.lr, eps=cfg.ppo.adam_eps)
        self.pool = SelfBCPool(cfg.self_bc, policy.config.encoder_feature_dim)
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
        rounds = []
        for r in range(cfg.rounds_per_iteration):
            first = TRAIN_SEED_BASE * (cfg.seed + 1) + self.episodes_done + r * cfg.env.num_envs
            seeds = list(range(first, first + cfg.env.num_envs))
            rounds.append(collect_episodes(envs, self.policy, self._reward, seeds, cfg.max_steps, self.generator))
        batch = _cat_rollouts([_pad_steps(b, cfg.max_steps) for b in rounds])
        rollout_s = time.perf_counter() - t0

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
        self.policy.eval()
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

    def warmup_features(self, envs) -> torch.Tensor:
        """Encoder features of every frame of `warmup_episodes` uniformly random episodes."""
        frames = []

        def act(obs):
            frames.append(self.policy.features(images_of(obs)))
            return random_act(obs)

        random_act = random_actions(envs, WARMUP_SEED_BASE)
        seeds = list(range(WARMUP_SEED_BASE, WARMUP_SEED_BASE + self.cfg.warmup_episodes))
        evaluate_without_truth(envs, act, seeds, self.cfg.max_steps)
        return torch.cat(frames)

    def _reward(self, features: torch.Tensor, audio: np.ndarray, step: np.ndarray):
        return self.reward(features, step_formants(audio, self.cfg.env.sample_rate), step)

    def validate(self, envs) -> dict:
        seeds = list(range(self.cfg.eval.seed_start, self.cfg.eval.seed_start + self.cfg.eval.episodes))
        summary = summarise(evaluate(envs, greedy_actions(self.policy, envs), seeds, self.cfg.max_steps))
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
            for (section, name), value in ADDED_FIELDS.items():
                before.get(section, {}).setdefault(name, value)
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
        scalars = {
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
        logger.info("resumed %s at iteration %d (%d episodes)", self.out, self.iteration, self.episodes_done)
