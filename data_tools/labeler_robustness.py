"""The labeler on held-out recordings, clean and through each nuisance -> results/labeler_robustness.{json,png}.

    ucmr-labeler-robustness            # CPU scale, a few minutes on 2 cores

The labeler's configuration is frozen before this runs: its defaults were chosen on development
recordings (simulator episodes of seed 0 and the first-principles recordings of seeds 0-3), never on
the episodes scored here; the noise floor's estimate (`ResonanceConfig.floor_frames`) was chosen on
validation pairs of seeds 300/400, 500/600 and 700/800. Per source (the three simulated tasks, audio only;
first-principles pours into vessels 8-30 cm tall, `ucmr_policy.testing.pour_audio`, and the same
pours trimmed to the pour itself, as a user's phone clips are; and simulated water pours into three
other containers, glasses and a jug 8-20 cm tall), one set of episodes is fitted
on and another set, of other seeds, is scored against the truth:

- own fit: each nuisance preset (`ucmr_policy.audio.realism`) applied to both sets, the labeler
  fitted on the fit set as finalize would, scored on the held-out set;
- cross preset: fitted on one preset's fit set, applied to another preset's held-out set (e.g. a
  labeler fitted on clean simulator audio labelling phone-like audio);
- sweeps: accuracy against background SNR and against reverberation time (the figure).

Targets (issue): >= 95 % clean and >= 90 % with every nuisance combined ("phone"), per source.

Real pours (`data_tools.real_pours`: the annotated phone clip, trimmed to the pour, and eight ESC-50
pouring clips) are their own source, `real`: they carry no window truth, so what is scored is what
must hold on them: the trimmed phone clip >= `target_real_pour_in` pour-in, and no clip more than
`max_real_pour_out` pour-out (none of them is water poured on a table), for a labeler fitted on the
nine clips themselves and for each simulated source's clean labeler applied to them.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from data_tools import cli
from ucmr_policy.audio.labeler import AudioLabeler, LabelerConfig, LabelerError, accuracy_table, track_windows
from ucmr_policy.audio.realism import NUISANCES, AudioRealism, realism_preset
from ucmr_policy.constants import DEFAULT_SAMPLE_RATE

SOURCES = ("water", "quantitative", "sand", "containers", "vessels", "trimmed")
# Simulated vessels beyond the env's three cups (water task): a short and a tall glass and a jug,
# 8-20 cm tall (a 28 cm vessel's rim is out of the scripted performer's reach; the first-principles
# "vessels" source covers 8-30 cm).
CONTAINERS = (("glass_short", 0.032, 0.08), ("glass_tall", 0.028, 0.15), ("jug", 0.045, 0.20))


@dataclass
class RobustnessConfig:
    sources: list[str] = field(default_factory=lambda: list(SOURCES))
    fit_demos: int = 8  # per simulated task: demos (half successes) + exploration episodes to fit on ...
    fit_explore: int = 4
    held_demos: int = 8  # ... and to score, from other seeds
    held_explore: int = 4
    vessel_recordings: int = 12  # first-principles recordings per set
    fit_seed: int = 100
    held_seed: int = 200
    presets: list[str] = field(default_factory=lambda: ["clean", *NUISANCES, "phone", "kitchen"])
    cross: list[str] = field(
        default_factory=lambda: ["clean->phone", "clean->kitchen", "clean->noise", "clean->room", "phone->clean"]
    )
    snr_db: list[float] = field(default_factory=lambda: [40.0, 30.0, 25.0, 20.0, 15.0, 10.0])
    rt60_s: list[float] = field(default_factory=lambda: [0.2, 0.4, 0.6, 0.9, 1.2])
    sample_rate: int = DEFAULT_SAMPLE_RATE
    labeler: LabelerConfig = field(default_factory=LabelerConfig)
    target_clean: float = 0.95
    target_combined: float = 0.90
    real_clips: bool = True  # score the real pours (skipped, and said so, where they are absent)
    target_real_pour_in: float = 0.90
    max_real_pour_out: float = 0.05
    out: str = "results/labeler_robustness.json"
    figure: str = "results/figures/labeler_robustness.png"

    def __post_init__(self) -> None:
        problems = [f"unknown source {s!r} (choose from {SOURCES})" for s in self.sources if s not in SOURCES]
        for p in self.presets:
            try:
                realism_preset(p)
            except ValueError as err:
                problems.append(str(err))
        for c in self.cross:
            if "->" not in c:
                problems.append(f"cross case {c!r} must read 'fit_preset->apply_preset'")
        if problems:
            raise ValueError("bad labeler robustness config: " + "; ".join(problems))


@dataclass
class Recordings:
    """Clean episodes: (N, samples) audio, truth, episode and frame indices."""

    audio: np.ndarray
    truth: np.ndarray
    episode: np.ndarray
    frame: np.ndarray

    def through(self, realism: AudioRealism, sample_rate: int, seed: int) -> np.ndarray:
        out = np.empty_like(self.audio)
        for e in np.unique(self.episode):
            m = self.episode == e
            out[m] = realism.apply_windows(self.audio[m], sample_rate, np.random.default_rng([seed, int(e)]))
        return out


def simulated(task: str, demos: int, explore: int, seed: int, sample_rate: int, cups=(None,)) -> Recordings:
    """Audio-only episodes of the scripted performers (demos half successes, plus exploration), per cup."""
    from data_tools.collect import CollectConfig, make_plan, run_episode
    from ucmr_policy.constants import DEFAULT_CUP
    from ucmr_policy.envs.pouring_env import PouringEnv
    from ucmr_policy.envs.specs import CupSpec

    eps = []
    for i, cup in enumerate(cups):
        vessel = DEFAULT_CUP if cup is None else CupSpec(*cup)
        env = PouringEnv(task=task, cup=vessel, image_size=16, action_mode="continuous", sample_rate=sample_rate,
                         max_episode_steps=300, observe_pixels=False)  # fmt: skip
        plan = make_plan(CollectConfig(demos=demos, explore_episodes=explore, kinds=["demo", "explore"],
                                       seed=seed + 10_000 * i), task)  # fmt: skip
        eps += [run_episode(env, spec)[0] for spec in plan]
        env.close()
    return Recordings(
        np.concatenate([e.audio for e in eps]),
        np.concatenate([e.gt_label for e in eps]),
        np.concatenate([np.full(len(e.audio), i) for i, e in enumerate(eps)]),
        np.concatenate([np.arange(len(e.audio)) for e in eps]),
    )


def vessels(n: int, seed: int, sample_rate: int, trimmed: bool = False) -> Recordings:
    """First-principles pours into cylinders 8-30 cm tall, 3-6 cm in radius, filled to 20-90 %.

    Trimmed: a pour-in only, with 2-7 quiet windows at each end, as a phone clip cut to the pour itself.
    """
    from ucmr_policy.constants import NOISE, POUR_IN, POUR_OUT
    from ucmr_policy.physics import air_column_resonances
    from ucmr_policy.testing.pour_audio import PourRecipe, Segment, pour_dataset

    rng = np.random.default_rng(seed)
    quiet = (2, 8) if trimmed else (10, 30)
    layouts = []
    for i in range(n):
        height, radius = rng.uniform(0.08, 0.30), rng.uniform(0.03, 0.06)
        fill = rng.uniform(0.2, 0.9)
        start_hz = float(air_column_resonances(height, radius, 1)[0])
        end_hz = float(air_column_resonances(height * (1 - fill), radius, 1)[0])
        pour = Segment(POUR_IN, int(rng.integers(*((100, 240) if trimmed else (60, 160)))), start_hz, end_hz)
        spill = Segment(POUR_OUT, int(rng.integers(20, 60)))
        body = [pour] if trimmed else [[pour], [pour, spill], [spill]][i % 3]
        layouts.append([Segment(NOISE, int(rng.integers(*quiet))), *body, Segment(NOISE, int(rng.integers(*quiet)))])
    audio, truth, episode, frame = pour_dataset(layouts, PourRecipe(sample_rate=sample_rate), seed=seed)
    return Recordings(audio.astype(np.float32), truth, episode, frame)


def recordings(source: str, cfg: RobustnessConfig, held: bool) -> Recordings:
    seed = cfg.held_seed if held else cfg.fit_seed
    if source in ("vessels", "trimmed"):
        return vessels(cfg.vessel_recordings, seed, cfg.sample_rate, trimmed=source == "trimmed")
    demos, explore = (cfg.held_demos, cfg.held_explore) if held else (cfg.fit_demos, cfg.fit_explore)
    if source == "containers":
        per_cup = max(2, demos // 2)
        return simulated("water", per_cup, max(1, explore // 2), seed, cfg.sample_rate, cups=CONTAINERS)
    return simulated(source, demos, explore, seed, cfg.sample_rate)


def fit_on(audio, fit: Recordings, cfg: RobustnessConfig) -> AudioLabeler | LabelerError:
    """The labeler fitted on one set's audio, or its refusal (a result too)."""
    sr = cfg.sample_rate
    try:
        return AudioLabeler.fit(
            track_windows(audio, fit.episode, fit.frame, sr, cfg.labeler.resonance), sr, cfg.labeler
        )
    except LabelerError as err:
        return err


def score(labeler: AudioLabeler | LabelerError, held_audio, held: Recordings, cfg: RobustnessConfig) -> dict:
    """A fitted labeler's accuracy on the held-out set's audio."""
    if isinstance(labeler, LabelerError):
        return {"accuracy": None, "refused": str(labeler)}
    labels = labeler.predict(
        track_windows(held_audio, held.episode, held.frame, cfg.sample_rate, cfg.labeler.resonance)
    )
    table = accuracy_table(labels, held.truth)
    return {"accuracy": table["accuracy"], "recall": table["recall"], "kinds_found": labeler.report["kinds_found"]}


def score_source(source: str, cfg: RobustnessConfig, bar, clean_labelers: dict | None = None) -> dict:
    """Presets, cross-preset cases and both sweeps for one source; each labeler is fitted once (the
    clean one is kept in `clean_labelers[source]` for the real pours)."""
    fit, held = recordings(source, cfg, held=False), recordings(source, cfg, held=True)
    held_audio: dict = {}  # preset -> the held-out set through it
    fitted: dict = {}  # preset -> the labeler fitted on the fit set through it

    def held_through(name: str) -> np.ndarray:
        if name not in held_audio:
            held_audio[name] = held.through(realism_preset(name), cfg.sample_rate, seed=2)
        return held_audio[name]

    def fitted_on(name: str) -> AudioLabeler | LabelerError:
        if name not in fitted:
            fitted[name] = fit_on(fit.through(realism_preset(name), cfg.sample_rate, seed=1), fit, cfg)
        return fitted[name]

    def sweep(chains: dict[str, AudioRealism], seeds: tuple[int, int]) -> dict:
        """Per chain: fitted on the fit set through it, and the clean labeler, both on the held-out set."""
        out = {}
        for key, chain in chains.items():
            own = fit_on(fit.through(chain, cfg.sample_rate, seeds[0]), fit, cfg)
            through_held = held.through(chain, cfg.sample_rate, seeds[1])
            out[key] = {
                "own_fit": score(own, through_held, held, cfg)["accuracy"],
                "clean_fit": score(fitted_on("clean"), through_held, held, cfg)["accuracy"],
            }
        bar.update()
        return out

    r: dict = {"fit_windows": int(len(fit.truth)), "held_windows": int(len(held.truth))}
    r["presets"] = {p: score(fitted_on(p), held_through(p), held, cfg) for p in cfg.presets}
    bar.update()
    r["cross"] = {}
    for case in cfg.cross:
        a, b = case.split("->")
        r["cross"][case] = score(fitted_on(a), held_through(b), held, cfg)
    bar.update()
    r["snr"] = sweep({str(snr): AudioRealism(noise_snr_db=snr) for snr in cfg.snr_db}, (3, 4))
    r["rt60"] = sweep({str(t): AudioRealism(mic_distance_m=1.0, reverb_rt60_s=t) for t in cfg.rt60_s}, (5, 6))
    if clean_labelers is not None:
        clean_labelers[source] = fitted_on("clean")
    return r


def score_real(cfg: RobustnessConfig, clean_labelers: dict) -> dict:
    """Label shares per real clip, fitted on the clips themselves and each source's clean labeler applied."""
    from data_tools.real_pours import as_windows, load_real_pours, real_pours_dir
    from ucmr_policy.constants import NOISE, POUR_IN, POUR_OUT, window_samples

    if real_pours_dir() is None:
        return {"skipped": "no real pour recordings (tests/data/real_pours/ or $UCMR_REAL_POURS)"}
    pours = load_real_pours(cfg.sample_rate)
    windows = [as_windows(p.samples, window_samples(cfg.sample_rate)) for p in pours]
    episode = np.concatenate([np.full(len(w), i) for i, w in enumerate(windows)])
    frame = np.concatenate([np.arange(len(w)) for w in windows])
    tracks = track_windows(np.concatenate(windows), episode, frame, cfg.sample_rate, cfg.labeler.resonance)

    def shares(labeler: AudioLabeler | LabelerError) -> dict:
        if isinstance(labeler, LabelerError):
            return {"refused": str(labeler)}
        labels = labeler.predict(tracks)
        clips = {
            p.name: {name: float((labels[episode == i] == code).mean())
                     for name, code in (("noise", NOISE), ("pour_in", POUR_IN), ("pour_out", POUR_OUT))}
            for i, p in enumerate(pours)
        }  # fmt: skip
        trimmed = [p.name for p in pours if p.trimmed]
        return {
            "clips": clips,
            "trimmed_pour_in_met": all(clips[n]["pour_in"] >= cfg.target_real_pour_in for n in trimmed),
            "pour_out_met": all(c["pour_out"] <= cfg.max_real_pour_out for c in clips.values()),
        }

    try:
        own = AudioLabeler.fit(tracks, cfg.sample_rate, cfg.labeler)
    except LabelerError as err:
        own = err
    return {
        "windows": int(len(episode)),
        "fitted_on_real": shares(own),
        "applied_from": {source: shares(labeler) for source, labeler in clean_labelers.items()},
    }


def run(cfg: RobustnessConfig) -> dict:
    t0 = time.perf_counter()
    bar = tqdm(total=4 * len(cfg.sources), desc="labeler robustness", unit="step")
    clean_labelers: dict = {}
    results = {source: score_source(source, cfg, bar, clean_labelers) for source in cfg.sources}
    bar.close()
    real = score_real(cfg, clean_labelers) if cfg.real_clips else {"skipped": "real_clips=false"}

    def met(preset: str, target: float) -> dict:
        return {s: (results[s]["presets"].get(preset, {}).get("accuracy") or 0.0) >= target for s in results}

    out = {
        "command": cli.command_line("ucmr-labeler-robustness", []),
        "wall_s": time.perf_counter() - t0,
        "targets": {
            "clean": {"target": cfg.target_clean, "met": met("clean", cfg.target_clean)},
            "phone (all nuisances)": {"target": cfg.target_combined, "met": met("phone", cfg.target_combined)},
        },
        "presets": {p: asdict(realism_preset(p)) for p in cfg.presets},
        "config": asdict(cfg),
        "sources": results,
        "real": real,
    }
    out = cli.write_result(out, Path(cfg.out).with_suffix(""))
    plot(out, cfg.figure)
    return out


def plot(out: dict, figure: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, sweep, xlabel in ((axes[0], "snr", "background SNR below the pour (dB)"),
                              (axes[1], "rt60", "reverberation time RT60 (s), mic at 1 m")):  # fmt: skip
        for i, (source, r) in enumerate(out["sources"].items()):
            xs = [float(k) for k in r[sweep]]
            for fit, style in (("own_fit", "-"), ("clean_fit", "--")):
                ys = [100 * (v[fit] if v[fit] is not None else np.nan) for v in r[sweep].values()]
                ax.plot(xs, ys, style, marker="o", color=f"C{i}", label=f"{source}, {fit.replace('_', ' ')}")
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].invert_xaxis()
    axes[0].set_ylabel("held-out window accuracy (%)")
    axes[1].legend(fontsize=7, ncol=2)
    fig.suptitle("Audio labeler on held-out episodes (dashed: fitted on clean audio, applied to the degraded)")
    fig.tight_layout()
    Path(figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from data_tools.cli import run_cli

    def body(cfg: RobustnessConfig) -> None:
        out = run(cfg)
        summary = {s: {p: r["presets"][p]["accuracy"] for p in r["presets"]} for s, r in out["sources"].items()}
        print(json.dumps({"accuracy": summary, "targets": out["targets"], "out": cfg.out}))

    return run_cli(RobustnessConfig, body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
