"""`ucmr-ec2`: few-shot BC through EC², R3M and UCMR representations -> results/ec2_<scale>.{json,md}.

    ucmr-ec2 --config_path recipes/configs/ec2_fewshot_cpu.yaml     # CPU scale
    ucmr-ec2 --config_path recipes/configs/ec2_fewshot_paper.yaml   # the appendix's scale (GPU)

The protocol (EC² appendix A.3 and C, R3M's evaluation), every step resumable:
1. demos: per task, `pretrain_demos` scripted demonstrations for pre-training (their videos and
   instructions only, never their actions) and, from other seeds, `max(demo_counts)` demos for BC
   (`ucmr-bc-demos`); the 5- and 10-demo sets are the first 5 and 10 of those.
2. pre-training on the pre-training videos of all tasks: EC² (the referential game, then masked
   trajectory completion prompted by the emergent message and the instruction's sentence
   embedding in turn) and R3M (time-contrastive, language alignment, sparsity). BC-Z is a BC method:
   its pre-training is multi-task BC on the same demos, so it alone also reads their actions (its
   FiLM ResNet, conditioned on another demo's video, with the language regression). The UCMR encoder
   is the one given by `ucmr_encoder_path` (trained on pouring frames; no row without it).
3. BC: per task, demo count, instruction kind (language: the instruction's sentence embedding;
   video: the first pre-training demo's video of that task), representation and seed, the few-shot
   BC policy (`--policy.type=fewshot_bc`: frozen representation, BatchNorm + MLP [256, 256]; BC-Z's
   is its FiLM ResNet conditioned on the instruction's task embedding) trains
   its head for `bc_steps` on the demo frames (representations computed once: the representation is
   frozen) with Adam at `lr`, batch `batch_size`, and is evaluated every `eval_every` steps on
   `eval_episodes` rollouts from seeds no demo used; success is the env's judgement at the final
   step. Reported: the best evaluation (R3M's "max over checkpoints") and the last, mean ± std over
   seeds.
Each BC run writes `<runs_dir>/<task>/<representation>_<instruction>_<demos>_seed<k>.json` when it
ends; a rerun skips finished runs. `runs_dir` (default `<work>/runs`; the scale configs put it under
`results/` so finished runs are committed as they accumulate and survive a lost `outputs/`) also
holds the protocol the runs were made with (`protocol.json`) and a fingerprint of each pre-trained
model (`models.json`): a call whose models differ (say, retrained after `<work>` was lost and not
bit-identical) is refused instead of mixing runs of two models. The table sits beside the
appendix's Table 1 (Franka Kitchen, which cannot be fetched here: its numbers are for orientation,
not a like-for-like comparison).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from data_tools import cli
from data_tools.cli import parse_config
from recipes.stats import compare, format_pm, mean_std, seeds_label
from ucmr_policy.encoders.base import images_from_hwc

# The appendix's Table 1 (Franka Kitchen): success % by (demos, instruction) and method.
APPENDIX_TABLE = {
    (10, "language"): {"ec2": 48.4, "r3m": 41.8},
    (10, "video"): {"ec2": 53.6, "r3m": 45.7},
    (25, "language"): {"ec2": 59.8, "r3m": 56.0},
    (25, "video"): {"ec2": 63.2, "r3m": 58.7},
}
REPRESENTATIONS = ("ec2", "r3m", "bcz", "ucmr")
INSTRUCTIONS = ("language", "video")


@dataclass
class EC2FewShotConfig:
    scale: str = "cpu"
    tasks: list[str] = field(default_factory=lambda: ["drawer-open-v3", "button-press-topdown-v3", "water"])
    demo_counts: list[int] = field(default_factory=lambda: [5, 10, 25])
    instructions: list[str] = field(default_factory=lambda: list(INSTRUCTIONS))
    representations: list[str] = field(default_factory=lambda: list(REPRESENTATIONS))
    seeds: int = 5
    pretrain_demos: int = 10  # per task, for EC² and R3M pre-training (videos + instructions only)
    demo_seed: int = 0  # BC demos: attempts demo_seed + k
    pretrain_seed: int = 100_000  # pre-training demos
    eval_seed: int = 200_000  # evaluation rollouts
    horizon: int = 150  # MetaWorld steps per episode (paper 500)
    pour_max_ticks: int = 300
    image_size: int = 64
    ec2_config: str = "recipes/configs/ec2_cpu.yaml"
    r3m_steps: int = 300
    r3m_batch_size: int = 8
    r3m_backbone: str = "resnet_small"
    bcz_steps: int = 300  # BC-Z's gin: 50,000
    bcz_videos_per_batch: int = 4  # demos per BC-Z step (batch_size samples in all)
    bcz_lr: float = 2.5e-4  # BC-Z's gin
    bcz_backbone: str = "resnet_small"  # FiLM trunk and video encoder (BC-Z: resnet18)
    ucmr_encoder_path: str | None = "outputs/encoder_cpu_v2/encoder"
    ec2_history: int = 0  # frames EC²'s BC head reads (0: the model's own, A.3's current + 9 past)
    bc_steps: int = 2000  # paper 20,000 (A.3)
    batch_size: int = 32  # A.3
    lr: float = 1e-3  # A.3
    eval_every: int = 1000
    eval_episodes: int = 10  # R3M: 50
    work: str = "outputs/ec2_fewshot/cpu"
    runs_dir: str | None = None  # finished runs, protocol.json, models.json (default <work>/runs)
    results_dir: str = "results"
    ablations: list[str] = field(default_factory=list)  # results JSONs of variants, shown beside the table
    progress: bool = True

    def __post_init__(self) -> None:
        problems = []
        for name, allowed in (("instructions", INSTRUCTIONS), ("representations", REPRESENTATIONS)):
            bad = [x for x in getattr(self, name) if x not in allowed]
            if bad:
                problems.append(f"unknown {name} {bad}: choose from {allowed}")
        if not self.demo_counts or min(self.demo_counts) < 1:
            problems.append(f"demo_counts must be positive, got {self.demo_counts}")
        if self.seeds < 1 or self.eval_episodes < 1 or self.bc_steps < 1 or self.eval_every < 1:
            problems.append("seeds, eval_episodes, bc_steps and eval_every must be >= 1")
        if self.ec2_history < 0:
            problems.append(f"ec2_history must be >= 0 (0: the model's own), got {self.ec2_history}")
        if self.pretrain_demos < 2:
            problems.append(f"pretrain_demos must be >= 2 (the game needs distractors), got {self.pretrain_demos}")
        if problems:
            raise ValueError("bad ucmr-ec2 config: " + "; ".join(problems))

    @property
    def root(self) -> Path:
        return Path(self.work)

    @property
    def runs(self) -> Path:
        return Path(self.runs_dir) if self.runs_dir else self.root / "runs"


# -- 1. demos ------------------------------------------------------------------------------------
def demos_config(cfg: EC2FewShotConfig, kind: str, demos: int):
    from data_tools.bc_demos import BCDemosConfig

    seed = cfg.demo_seed if kind == "bc" else cfg.pretrain_seed
    return BCDemosConfig(tasks=list(cfg.tasks), demos=demos, root=str(cfg.root / kind), horizon=cfg.horizon,
                         pour_max_ticks=cfg.pour_max_ticks, image_size=cfg.image_size, seed=seed,
                         progress=cfg.progress)  # fmt: skip


def make_demos(cfg: EC2FewShotConfig) -> None:
    from data_tools.bc_demos import make_task_demos

    for kind, n in (("pretrain", cfg.pretrain_demos), ("bc", max(cfg.demo_counts))):
        dc = demos_config(cfg, kind, n)
        for task in cfg.tasks:
            make_task_demos(dc, task)


def load_episodes(root: Path) -> list[dict]:
    """Every episode of a BC demo dataset: frames (T, H, W, 3) uint8, state, action, and its instruction
    (the LeRobot task string: "open the drawer", not the task's name)."""
    from data_tools.dataset import episode_instructions, iter_episode_frames, read_columns
    from ucmr_policy.constants import ACTION_KEY, STATE_KEY

    cols = read_columns(root, ["episode_index", "frame_index", STATE_KEY, ACTION_KEY])
    instructions = episode_instructions(root)
    out = []
    for ep, frames in iter_episode_frames(root):
        rows = np.flatnonzero(cols["episode_index"] == ep)
        rows = rows[np.argsort(cols["frame_index"][rows])]
        out.append({"frames": frames, "state": np.asarray(cols[STATE_KEY][rows], np.float32),
                    "action": np.asarray(cols[ACTION_KEY][rows], np.float32), "task": instructions[ep]})  # fmt: skip
    return out


# -- 2. pre-training -----------------------------------------------------------------------------
# Where each pre-trained model is saved under `work` (found there: loaded, not trained again).
SAVED_MODEL = {"ec2": "ec2/model", "r3m": "r3m/encoder", "bcz": "bcz/encoder"}
PRETRAIN_TIMES = "pretrain_wall_s.json"  # {representation: seconds its pre-training took}


def saved_model(cfg: EC2FewShotConfig, name: str) -> Path | None:
    path = cfg.root / SAVED_MODEL[name]
    return path if (path / "model.safetensors").exists() else None


def pretraining_set(cfg: EC2FewShotConfig) -> list[dict]:
    """The pre-training demos of every task, each with its video (T, 3, H, W) uint8."""
    episodes = [ep for task in cfg.tasks for ep in load_episodes(cfg.root / "pretrain" / task)]
    for ep in episodes:
        ep["video"] = images_from_hwc(ep["frames"])
    return episodes


def pretrain_ec2(cfg: EC2FewShotConfig, videos, sentences: torch.Tensor):
    from ucmr_policy.fewshot.ec2 import EC2Model
    from ucmr_policy.fewshot.ec2_train import EC2TrainConfig, EC2Trainer

    if saved := saved_model(cfg, "ec2"):
        return EC2Model.load(saved)
    tc = parse_config(EC2TrainConfig, [f"--config_path={cfg.ec2_config}"])
    tc = dataclasses.replace(tc, prompt="both", output_dir=str(cfg.root / "ec2"), progress=cfg.progress)
    return EC2Trainer(tc, videos, sentences).train()


def pretrain_r3m(cfg: EC2FewShotConfig, videos, sentences: torch.Tensor):
    from ucmr_policy.fewshot.r3m import R3MConfig, R3MEncoder, R3MTrainConfig, train_r3m

    if saved := saved_model(cfg, "r3m"):
        return R3MEncoder.from_pretrained(str(saved))
    length = min(len(v) for v in videos)  # R3M's loader reads equal-length clips: the first `length` frames
    stacked = torch.stack([v[:length] for v in videos])
    batch = min(cfg.r3m_batch_size, len(videos))
    model = R3MConfig(backbone=cfg.r3m_backbone, image_size=cfg.image_size, lang_dim=sentences.shape[1],
                      num_negatives=min(3, batch - 1))  # R3M's 3 other videos, fewer in a tiny set  # fmt: skip
    tc = R3MTrainConfig(model=model, steps=cfg.r3m_steps, batch_size=batch,
                        output_dir=str(cfg.root / "r3m"), save_every=max(1, cfg.r3m_steps // 5),
                        progress=cfg.progress)  # fmt: skip
    return train_r3m(tc, stacked, sentences)[0]


def pretrain_bcz(cfg: EC2FewShotConfig, episodes: list[dict], sentences: torch.Tensor):
    from ucmr_policy.fewshot.bcz import BCZConfig, BCZEncoder, BCZTrainConfig, train_bcz

    if saved := saved_model(cfg, "bcz"):
        return BCZEncoder.from_pretrained(str(saved))
    states = [torch.from_numpy(ep["state"]) for ep in episodes]
    actions = [torch.from_numpy(ep["action"]) for ep in episodes]
    model = BCZConfig(backbone=cfg.bcz_backbone, video_backbone=cfg.bcz_backbone, image_size=cfg.image_size,
                      lang_dim=sentences.shape[1], proprio_dim=max(s.shape[1] for s in states),
                      action_dim=max(a.shape[1] for a in actions))  # fmt: skip
    tc = BCZTrainConfig(model=model, steps=cfg.bcz_steps, batch_size=cfg.batch_size,
                        videos_per_batch=cfg.bcz_videos_per_batch, lr=cfg.bcz_lr, output_dir=str(cfg.root / "bcz"),
                        save_every=max(1, cfg.bcz_steps // 5), progress=cfg.progress)  # fmt: skip
    return train_bcz(tc, [ep["video"] for ep in episodes], states, actions, sentences)[0].encoder


def ec2_game(cfg: EC2FewShotConfig, model, episodes: list[dict]) -> dict:
    """What the EC² model's messages tell apart (`referential_game_report` over the pre-training
    videos, grouped by task) and how long it was pre-trained: the table's comparison reads it."""
    from ucmr_policy.fewshot.ec2_train import EC2TrainConfig, referential_game_report

    tc = parse_config(EC2TrainConfig, [f"--config_path={cfg.ec2_config}"])
    report = referential_game_report(model, [ep["video"] for ep in episodes], [ep["task"] for ep in episodes])
    return report | {"game_steps": tc.game.steps, "completion_steps": tc.completion.steps}


# -- 3. BC ---------------------------------------------------------------------------------------
def make_policy(representation: str, module, instruction: str, state_dim: int, action_dim: int, image_size: int,
                ec2_history: int = 0):  # fmt: skip
    """`ec2_history`: frames EC²'s head reads, 0 for the model's own (`EC2Config.history`)."""
    from ucmr_policy.fewshot.policies.fewshot_bc import FewShotBCConfig, FewShotBCPolicy

    rep_cfg = dataclasses.asdict(module.config)  # the architecture; the weights are copied in below
    rep_cfg.pop("pretrained_path", None)
    history = 1
    if representation == "ec2":  # the history is not part of the architecture: the same weights read any
        history = rep_cfg["history"] = ec2_history or module.config.history
    pc = FewShotBCConfig(representation=representation, representation_config=rep_cfg, prompt_kind=instruction,
                         history=history, device="cpu")  # fmt: skip
    pc.default_features((3, image_size, image_size), state_dim, action_dim)
    policy = FewShotBCPolicy(pc)
    policy.load_representation_weights(module)
    return policy


def windows(encoded: torch.Tensor, history: int) -> torch.Tensor:
    """(T, F) -> (T, history, F): each frame's encoding with the ones before it (the first repeated),
    what `select_action` sees at that frame."""
    idx = torch.arange(len(encoded))[:, None] + torch.arange(1 - history, 1)[None]
    return encoded[idx.clamp_min(0)]


@torch.no_grad()
def represent_demos(policy, demos: list[dict], chunk: int = 64) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The frozen representation of every demo frame, states and actions. A frame's encoding by the
    frozen model is the same in every run (seed, demo count, and the instruction unless it conditions
    the frame encoder, as BC-Z's FiLM does), so it is computed once per representation (and prompt)
    and kept with the demo (`ep["encoded"]`) for the other runs of this call."""
    rep, name = policy.representation, policy.config.representation
    key = (name, rep.prompt.cpu().numpy().tobytes()) if rep.conditions_frames else name
    reps, states, actions = [], [], []
    for ep in demos:
        cache = ep.setdefault("encoded", {})
        if key not in cache:
            frames = images_from_hwc(ep["frames"])
            cache[key] = torch.cat([rep.per_frame(frames[i : i + chunk]) for i in range(0, len(frames), chunk)])
        history = windows(cache[key], policy.config.history)
        for i in range(0, len(history), chunk):
            reps.append(rep.combine(history[i : i + chunk]))
        states.append(torch.from_numpy(ep["state"]))
        actions.append(torch.from_numpy(ep["action"]))
    return torch.cat(reps), torch.cat(states), torch.cat(actions)


@torch.no_grad()
def evaluate(policy, source, episodes: int, seed: int, max_steps: int) -> float:
    """Success rate over `episodes` rollouts (the env's judgement at the final step); actions are clipped to
    the env's action box (MetaWorld clips them itself, the pour env refuses them)."""
    from ucmr_policy.constants import OBS_AGENT_POS, OBS_PIXELS

    env, wins = source.environment(), 0
    policy.eval()
    for e in range(episodes):
        obs, info = source.reset(seed + e)
        policy.reset()
        for _ in range(max_steps):
            state = torch.from_numpy(np.asarray(obs[OBS_AGENT_POS], np.float32))[None]
            batch = {policy.config.image_key: images_from_hwc(obs[OBS_PIXELS][None]), policy.config.state_key: state}
            action = policy.select_action(batch)[0].numpy()  # the head is unbounded: clip to the env's box
            obs, _, terminated, truncated, info = env.step(np.clip(action, env.action_space.low, env.action_space.high))
            if terminated or truncated:
                break
        wins += bool(info["is_success"])
    return wins / episodes


def task_source(cfg: EC2FewShotConfig, task: str):
    """The env a task's demos were recorded in (`ucmr-bc-demos`), to evaluate BC policies in. Building it
    costs seconds (MetaWorld compiles its model), so one serves every run of the task: each evaluation
    rollout starts with `reset(seed)`, as each demo attempt did in the one env that recorded them all."""
    from data_tools.bc_demos import demo_source

    return demo_source(demos_config(cfg, "bc", max(cfg.demo_counts)), task)


def bc_run(cfg: EC2FewShotConfig, task: str, representation: str, instruction: str, n: int, seed: int,
           module, demos: list[dict], prompt_video: torch.Tensor, sentence: torch.Tensor,
           source) -> dict:  # fmt: skip
    """One few-shot BC run; `source` is the task's `task_source` (its caller builds and closes it)."""
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    d = demos[:n]
    policy = make_policy(representation, module, instruction, d[0]["state"].shape[1], d[0]["action"].shape[1],
                         cfg.image_size, cfg.ec2_history)  # fmt: skip
    if instruction == "language":
        policy.set_instruction(sentence=sentence)
    else:
        policy.set_instruction(video=prompt_video)
    policy.train()
    reps, states, actions = represent_demos(policy, d)
    opt = torch.optim.Adam(policy.get_optim_params(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(seed)
    max_steps = source.horizon
    evals = []
    for step in range(1, cfg.bc_steps + 1):
        idx = torch.randint(0, len(reps), (cfg.batch_size,), generator=gen)  # with replacement, as R3M
        loss = ((policy.act(reps[idx], states[idx]) - actions[idx]) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % cfg.eval_every == 0 or step == cfg.bc_steps:
            rate = evaluate(policy, source, cfg.eval_episodes, cfg.eval_seed + 1000 * seed, max_steps)
            evals.append({"step": step, "success": rate, "loss": loss.item()})
            policy.train()
    return {"task": task, "representation": representation, "instruction": instruction, "demos": n, "seed": seed,
            "evals": evals, "best": max(e["success"] for e in evals), "final": evals[-1]["success"],
            "wall_s": round(time.perf_counter() - t0, 1)}  # fmt: skip


def ridge_r2(x_fit: torch.Tensor, y_fit: torch.Tensor, x_test: torch.Tensor, y_test: torch.Tensor,
             ridge: float = 1.0) -> float:  # fmt: skip
    """R² on the test rows of a ridge regression fit on the fit rows (features standardised by the fit rows)."""
    mean, std = x_fit.mean(0), x_fit.std(0).clamp_min(1e-6)
    a, b = (x_fit - mean) / std, (x_test - mean) / std
    a, b = torch.cat([a, torch.ones(len(a), 1)], 1).double(), torch.cat([b, torch.ones(len(b), 1)], 1).double()
    w = torch.linalg.solve(a.T @ a + ridge * torch.eye(a.shape[1], dtype=a.dtype), a.T @ y_fit.double())
    sse, sst = ((b @ w - y_test) ** 2).sum(), ((y_test - y_test.mean()) ** 2).sum()
    return float(1 - sse / sst)


@torch.no_grad()
def progress_probe(cfg: EC2FewShotConfig, modules: dict, demos: dict[str, list[dict]], sentences: dict,
                   held_out: int = 5) -> dict:  # fmt: skip
    """{representation: {task: R²}}: how well the visual input of the BC head (language instruction)
    tells where a frame lies in its demo (0 first, 1 last), by a ridge regression fit on a task's BC demos
    but the last `held_out` (at most half) and scored on those. A representation that cannot tell the frames within a
    video apart scores about 0; the fixed ridge (1.0 on standardised features) is a diagnostic's, not tuned."""
    out = {}
    for rep, module in modules.items():
        out[rep] = {}
        for task, eps in demos.items():
            policy = make_policy(rep, module, "language", eps[0]["state"].shape[1], eps[0]["action"].shape[1],
                                 cfg.image_size, cfg.ec2_history).eval()  # fmt: skip
            policy.set_instruction(sentence=sentences[task])
            parts = [represent_demos(policy, [ep])[0] for ep in eps]
            places = [torch.linspace(0, 1, len(x), dtype=torch.float64) for x in parts]
            k = min(held_out, len(parts) // 2)  # a tiny set (tests) holds out half
            if k < 1:
                continue
            fit, test = slice(0, len(parts) - k), slice(len(parts) - k, None)
            out[rep][task] = ridge_r2(torch.cat(parts[fit]), torch.cat(places[fit]), torch.cat(parts[test]),
                                      torch.cat(places[test]))  # fmt: skip
    return out


def run_path(cfg: EC2FewShotConfig, task: str, representation: str, instruction: str, n: int, seed: int) -> Path:
    return cfg.runs / task / f"{representation}_{instruction}_{n}_seed{seed}.json"


# The grid may grow between calls (more tasks, seeds, demo counts, representations, instructions);
# everything else decides what a finished run means, so a work directory keeps one protocol.
GRID_FIELDS = ("tasks", "demo_counts", "instructions", "representations", "seeds", "progress", "results_dir",
               "runs_dir", "ablations")  # fmt: skip


def protocol(cfg: EC2FewShotConfig) -> dict:
    """The settings every saved demo, model and run of `cfg.work` was made with (the EC² config's text too)."""
    out = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in GRID_FIELDS}
    out["ec2_config_text"] = Path(cfg.ec2_config).read_text()
    return out


def check_protocol(cfg: EC2FewShotConfig) -> None:
    """Refuse to mix runs of two protocols in one work directory (a setting missing from the saved protocol is
    another protocol: no defaults are filled in); record the protocol on first use. This guards resuming;
    whether a committed table is current is DVC's to say (`ucmr-results-status`)."""
    path, current = cfg.runs / "protocol.json", protocol(cfg)
    if path.exists():
        saved = json.loads(path.read_text())
        differ = sorted(k for k in {*saved, *current} - set(GRID_FIELDS) if saved.get(k) != current.get(k))
        if differ:
            raise ValueError(f"{cfg.work} holds runs made with other settings ({', '.join(differ)}): "
                             "use another work directory or the same settings")  # fmt: skip
        return
    cfg.runs.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(current, indent=1))


def check_models(cfg: EC2FewShotConfig, modules: dict) -> None:
    """Refuse models other than the ones the finished runs were made with; record new ones."""
    from ucmr_policy.encoders.checkpoint import tensor_fingerprint

    path = cfg.runs / "models.json"
    saved = json.loads(path.read_text()) if path.exists() else {}
    now = {name: tensor_fingerprint(*m.state_dict().values()) for name, m in modules.items()}
    differ = sorted(k for k in now if k in saved and saved[k] != now[k])
    if differ:
        raise ValueError(f"the {', '.join(differ)} model(s) differ from those the runs in {cfg.runs} were made "
                         "with (retrained?): restore them, or use another runs_dir")  # fmt: skip
    if saved | now != saved:
        path.write_text(json.dumps(saved | now, indent=1))


def run(cfg: EC2FewShotConfig, argv: list[str] | None = None) -> dict:
    """`argv`: the command line that made `cfg`, recorded in the table (default: the scale's config file)."""
    from ucmr_policy.encoders import make_encoder
    from ucmr_policy.fewshot.sentence import load_sentence_encoder

    t0 = time.perf_counter()
    check_protocol(cfg)
    make_demos(cfg)
    episodes = pretraining_set(cfg)
    videos = [ep["video"] for ep in episodes]
    encoder = load_sentence_encoder()
    sentences = encoder.encode([ep["task"] for ep in episodes])
    modules = {}
    pretrain = {"ec2": (pretrain_ec2, videos), "r3m": (pretrain_r3m, videos), "bcz": (pretrain_bcz, episodes)}
    for name, (fn, data) in pretrain.items():
        if name in cfg.representations:
            # timed only when trained from scratch here: a resumed training's earlier part is unknown
            scratch = saved_model(cfg, name) is None and not (cfg.root / name / "checkpoints").exists()
            t = time.perf_counter()
            modules[name] = fn(cfg, data, sentences).eval()
            if scratch:
                times = cfg.root / PRETRAIN_TIMES
                done = json.loads(times.read_text()) if times.exists() else {}
                times.write_text(json.dumps(done | {name: round(time.perf_counter() - t, 1)}))
    if "ucmr" in cfg.representations and cfg.ucmr_encoder_path and Path(cfg.ucmr_encoder_path).exists():
        modules["ucmr"] = make_encoder("ucmr", path=cfg.ucmr_encoder_path).eval()
    check_models(cfg, modules)
    game = ec2_game(cfg, modules["ec2"], episodes) if "ec2" in modules else None
    jobs = [(t, r, i, n, s) for t in cfg.tasks for r in modules for i in cfg.instructions
            for n in sorted(cfg.demo_counts) for s in range(cfg.seeds)]  # fmt: skip
    todo = [j for j in jobs if not run_path(cfg, *j).exists()]
    demos = {t: load_episodes(cfg.root / "bc" / t) for t in cfg.tasks}
    task_sentences = {t: encoder.encode(demos[t][0]["task"])[0] for t in cfg.tasks}
    prompt_videos = {t: images_from_hwc(load_episodes(cfg.root / "pretrain" / t)[0]["frames"]) for t in cfg.tasks}
    sources = {}
    try:
        for job in tqdm(todo, desc="few-shot BC runs", disable=not cfg.progress):
            task, rep, instr, n, seed = job
            if run_path(cfg, *job).exists():  # finished meanwhile by another call (e.g. one per task)
                continue
            if n > len(demos[task]):
                raise ValueError(f"{n} demos asked of {task}, whose dataset has {len(demos[task])}")
            if task not in sources:
                sources[task] = task_source(cfg, task)
            result = bc_run(cfg, task, rep, instr, n, seed, modules[rep], demos[task], prompt_videos[task],
                            task_sentences[task], sources[task])  # fmt: skip
            path = run_path(cfg, *job)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.with_suffix(".tmp").write_text(json.dumps(result, indent=1))
            path.with_suffix(".tmp").replace(path)  # a run file is complete or absent
    finally:
        for source in sources.values():
            source.close()
    runs = [json.loads(run_path(cfg, *j).read_text()) for j in jobs]
    probe = progress_probe(cfg, modules, demos, task_sentences)
    command = "ucmr-ec2 " + shlex.join(argv) if argv else None
    return write_table(cfg, runs, time.perf_counter() - t0, game, probe, command)


# -- 4. the table --------------------------------------------------------------------------------
def cell_key(key: str) -> tuple[str, int, str, str]:
    """A summary key "task|demos|instruction|representation" as (task, demos, instruction, representation)."""
    task, demos, instruction, representation = key.split("|")
    return task, int(demos), instruction, representation


def summarize(runs: list[dict]) -> dict:
    """Per cell ("task|demos|instruction|representation"): {best, final: [mean, sample std] in % (std None
    for one seed), seeds}."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault((r["task"], r["demos"], r["instruction"], r["representation"]), []).append(r)
    return {
        "|".join(map(str, key)): {k: list(mean_std([100 * r[k] for r in rs])) for k in ("best", "final")}
        | {"seeds": len(rs)}
        for key, rs in sorted(groups.items())
    }


def _pm(pair: list) -> str:
    """A summary's stored [mean, sample std], printed as every table prints one."""
    return format_pm(*pair)


def order(first: list, second: list) -> str:
    """Above / below when the first [mean, std]'s mean is above / below the second's by at least the larger of
    their sample stds, else "within the spread" (`stats.compare`; a one-seed cell has no std, so no spread)."""
    direction, within = compare(tuple(first), tuple(second))
    return "within the spread" if within or direction == "tied" else direction


VERDICT = {"above": "holds", "below": "reversed", "within the spread": "within the spread"}


def appendix_orderings(results: dict) -> list[dict]:
    """Every ordering appendix Table 1 (`appendix_table`) makes, checked in each cell of ours it applies to:
    the order of its methods at each (demos, instruction) it has, and each method's order of the two
    instructions at each demo count it has both for. Each row: the ordering, the cell, our [mean, std]
    of the side the appendix puts first and of the other, and the verdict (`order`, as holds / reversed)."""
    best = {cell_key(k): v["best"] for k, v in results["summary"].items()}
    tasks = sorted({k[0] for k in best})
    appendix = {(int(k.split("|")[0]), k.split("|")[1]): v for k, v in results["appendix_table"].items()}
    checks = []  # (ordering, demos, instruction, (instruction, representation) first, ... second)
    for (n, instr), scores in sorted(appendix.items()):
        for a, b in itertools.permutations(sorted(scores), 2):
            if scores[a] > scores[b]:
                checks.append((f"{a} above {b}", n, instr, (instr, a), (instr, b)))
    for n in sorted({n for n, _ in appendix}):
        video, language = appendix.get((n, "video")), appendix.get((n, "language"))
        for rep in sorted(set(video or {}) & set(language or {})):
            if video[rep] != language[rep]:
                hi, lo = ("video", "language") if video[rep] > language[rep] else ("language", "video")
                checks.append((f"{rep}: {hi} above {lo}", n, "-", (hi, rep), (lo, rep)))
    rows, kinds = [], list(dict.fromkeys(c[0] for c in checks))
    for ordering, n, instr, (i1, r1), (i2, r2) in checks:
        for task in tasks:
            first, second = best.get((task, n, i1, r1)), best.get((task, n, i2, r2))
            if first is not None and second is not None:
                rows.append({"ordering": ordering, "task": task, "demos": n, "instruction": instr, "first": first,
                             "second": second, "verdict": VERDICT[order(first, second)]})  # fmt: skip
    return sorted(rows, key=lambda r: (kinds.index(r["ordering"]), r["task"], r["demos"], r["instruction"]))


def best_counts(summary: dict) -> dict[str, tuple[int, int]]:
    """Per representation: (cells where its best mean is the highest of the table or tied with it, cells)."""
    best = {cell_key(k): v["best"][0] for k, v in summary.items()}
    cells = sorted({k[:3] for k in best})
    reps = [r for r in REPRESENTATIONS if any(k[3] == r for k in best)]
    high = {c: max(best.get((*c, r), -1.0) for r in reps) for c in cells}
    return {r: (sum(best.get((*c, r)) == high[c] for c in cells), len(cells)) for r in reps}


def ablation_effect(summary: dict, ab: dict) -> dict | None:
    """EC²'s mean best success over the cells an ablation shares with the table, here and there, the standard
    error of their difference (seeds independent between the two calls; a one-seed cell adds no variance), and
    how often the ablated EC² is above this table's R3M; None when they share no EC² cell or the ablation
    changed nothing."""
    keys = [k for k in ab["summary"] if k in summary and k.endswith("|ec2")]
    if not keys or not ab["changed"]:
        return None
    mine, theirs = [summary[k] for k in keys], [ab["summary"][k] for k in keys]
    var = sum((s["best"][1] or 0.0) ** 2 / s["seeds"] for s in mine + theirs)
    r3m = {k: summary[k.removesuffix("ec2") + "r3m"] for k in keys if k.removesuffix("ec2") + "r3m" in summary}
    return {"cells": len(keys), "here": float(np.mean([m["best"][0] for m in mine])),
            "there": float(np.mean([t["best"][0] for t in theirs])), "se": float(np.sqrt(var)) / len(keys),
            "above_r3m": sum(ab["summary"][k]["best"][0] > r["best"][0] for k, r in r3m.items()),
            "vs_r3m": len(r3m)}  # fmt: skip


def markdown(results: dict) -> str:
    """The table of a results JSON (`write_table`): a pure function of it, numbers and mechanical comparisons
    only (what they mean is read in docs/results.md)."""
    summary, config = results["summary"], results["config"]
    scale = config["scale"]
    pretrain_s, runs_s = results["pretrain_wall_s"], sum(r["wall_s"] for r in results["runs"])
    appendix = results["appendix_table"]
    methods = sorted({m for v in appendix.values() for m in v})
    reps = [r for r in REPRESENTATIONS if any(cell_key(k)[3] == r for k in summary)]
    pretraining = ", ".join(f"{r} {round(pretrain_s[r])} s" if r in pretrain_s else f"{r} not recorded"
                            for r in reps if r in SAVED_MODEL)  # fmt: skip
    label = seeds_label(s["seeds"] for s in summary.values())
    lines = [f"# EC² few-shot BC ({scale} scale)", "",
             f"From `{results['command']}` (`{config['results_dir']}/ec2_{scale}.json`). Success % of the best "
             f"evaluation over checkpoints (R3M's measure), {label}, {config['eval_episodes']} evaluation rollouts "
             "per seed; the final policy's mean in brackets. The appendix's Table 1 (Franka Kitchen) beside it.", "",
             f"Wall time: the BC runs {round(runs_s)} s together (each run's in the JSON), pre-training "
             f"{pretraining or 'none'}, this call {round(results['wall_s_this_call'])} s.", "",
             "| task | demos | instruction | " + " | ".join(reps) + f" | appendix {' / '.join(methods)} |",
             "|---|---|---|" + "---|" * len(reps) + "---|"]  # fmt: skip
    for task, n, instr in sorted({cell_key(k)[:3] for k in summary}):
        cells = []
        for rep in reps:
            s = summary.get(f"{task}|{n}|{instr}|{rep}")
            cells.append("-" if s is None else f"{_pm(s['best'])} ({s['final'][0]:.1f})")
        paper = appendix.get(f"{n}|{instr}")
        ref = " / ".join(str(paper[m]) for m in methods) if paper else "-"
        lines.append(f"| {task} | {n} | {instr} | " + " | ".join(cells) + f" | {ref} |")
    return "\n".join(lines + comparison(results)) + "\n"


def comparison(results: dict) -> list[str]:
    """The appendix's orderings checked cell by cell and counted, the best representation per cell, the
    progress probe and the ablations beside the same cells: numbers and verdicts computed from the JSON."""
    summary = results["summary"]
    rows = appendix_orderings(results)
    lines = ["", "## Against the appendix", "",
             "Each ordering the appendix's Table 1 makes, in each of our cells at its demo counts: *holds* when our "
             "mean of the side it puts first is above the other's by more than the larger of their sample stds, "
             "*reversed* when below by more, else *within the spread*.", "",
             "| appendix ordering | task | demos | instruction | ours (first / second) | verdict |",
             "|---|---|--:|---|---|---|"]  # fmt: skip
    lines += [f"| {r['ordering']} | {r['task']} | {r['demos']} | {r['instruction']} | {_pm(r['first'])} / "
              f"{_pm(r['second'])} | {r['verdict']} |" for r in rows]  # fmt: skip
    lines += ["", "| appendix ordering | cells | holds | reversed | within the spread |", "|---|--:|--:|--:|--:|"]
    for ordering in dict.fromkeys(r["ordering"] for r in rows):
        verdicts = [r["verdict"] for r in rows if r["ordering"] == ordering]
        lines.append(f"| {ordering} | {len(verdicts)} | " + " | ".join(str(verdicts.count(v)) for v in VERDICT.values())
                     + " |")  # fmt: skip
    lines += ["", "| representation | best or tied best in |", "|---|--:|"]
    lines += [f"| {rep} | {k} of {n} cells |" for rep, (k, n) in best_counts(summary).items()]
    if probe := results.get("progress_probe") or {}:
        tasks = sorted({t for per_task in probe.values() for t in per_task})
        lines += ["", "Progress probe (`progress_probe`): R² of a ridge regression from the visual input of each BC "
                  "head (language instruction) to where a frame lies in its demo, fit on a task's BC demos but a few "
                  "held out (`progress_probe`'s `held_out`) and scored on those.", "",
                  "| representation | " + " | ".join(tasks) + " |", "|---|" + "--:|" * len(tasks)]  # fmt: skip
        lines += [f"| {rep} | " + " | ".join(f"{probe[rep].get(t, float('nan')):.2f}" for t in tasks) + " |"
                  for rep in REPRESENTATIONS if rep in probe]  # fmt: skip
    for missing in [a for a in results.get("ablations") or [] if a.get("missing")]:
        lines += ["", f"Ablation `{missing['path']}`: not run yet (its command is beside it in the config)."]
    for ab in results.get("ablations") or []:
        shared = sorted((k for k in ab.get("summary", {}) if k in summary), key=cell_key)
        if ab.get("missing") or not shared:
            continue
        changed = ", ".join(f"{k}={v}" for k, v in ab["changed"].items()) or "no setting"
        lines += ["", f"Ablation `{ab['command']}` ({changed} changed), best success %, "
                  f"{seeds_label(ab['summary'][k]['seeds'] for k in shared)}:", "",
                  "| cell | this table | ablation | ablation vs this table |", "|---|--:|--:|---|"]  # fmt: skip
        for key in shared:
            here, there = summary[key]["best"], ab["summary"][key]["best"]
            lines.append(f"| {key.replace('|', ' ')} | {_pm(here)} | {_pm(there)} | {order(there, here)} |")
        if effect := ablation_effect(summary, ab):
            diff = effect["there"] - effect["here"]
            lines += ["", f"Mean over the {effect['cells']} EC² cells both ran: this table {effect['here']:.1f}, "
                      f"the ablation {effect['there']:.1f}, difference {diff:+.1f} (standard error {effect['se']:.1f}; "
                      f"more than twice it: {'yes' if abs(diff) > 2 * effect['se'] else 'no'}). The ablated EC² is "
                      f"above this table's R3M in {effect['above_r3m']} of {effect['vs_r3m']} of those "
                      "cells."]  # fmt: skip
    return lines


def table_path(cfg: EC2FewShotConfig) -> Path:
    return Path(cfg.results_dir) / f"ec2_{cfg.scale}.json"


def ablation(cfg: EC2FewShotConfig, path: str) -> dict:
    """A variant's results (another `ucmr-ec2` call, e.g. `--ec2_history=1` on a few cells): the settings it
    changed and its summary, to stand beside the same cells of this table."""
    if not Path(path).exists():  # not run yet: the table says so
        return {"path": path, "missing": True}
    other = json.loads(Path(path).read_text())
    ignore = {*GRID_FIELDS, "work"}  # which cells it ran, and where: its summary says
    mine = dataclasses.asdict(cfg)
    changed = {k: v for k, v in other["config"].items() if k not in ignore and mine.get(k) != v}
    return {"path": path, "command": other["command"], "changed": changed, "summary": other["summary"]}


def write_table(cfg: EC2FewShotConfig, runs: list[dict], wall_s: float, ec2_game: dict | None = None,
                progress: dict | None = None, command: str | None = None) -> dict:  # fmt: skip
    """`ec2_game`: what `ec2_game` says of the EC² model behind the runs (None without EC²); `progress`:
    `progress_probe` of the representations."""
    summary = summarize(runs)
    times = cfg.root / PRETRAIN_TIMES
    pretrain_s = json.loads(times.read_text()) if times.exists() else {}
    out = {
        "command": command or f"ucmr-ec2 --config_path recipes/configs/ec2_fewshot_{cfg.scale}.yaml",
        "config": dataclasses.asdict(cfg),
        "wall_s_this_call": wall_s,
        "pretrain_wall_s": pretrain_s,
        "ec2_game": ec2_game,
        "progress_probe": progress,
        "ablations": [ablation(cfg, a) for a in cfg.ablations if Path(a).resolve() != table_path(cfg).resolve()],
        "summary": summary,
        "runs": runs,
        "appendix_table": {f"{n}|{i}": v for (n, i), v in APPENDIX_TABLE.items()},
    }
    return cli.write_result(out, table_path(cfg).with_suffix(""), markdown)


def main(argv: list[str] | None = None) -> int:
    import sys

    from data_tools.cli import run_cli

    args = list(sys.argv[1:] if argv is None else argv)
    return run_cli(EC2FewShotConfig, lambda cfg: run(cfg, args), args)


if __name__ == "__main__":
    raise SystemExit(main())
