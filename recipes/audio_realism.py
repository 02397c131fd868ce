"""Does simulated pour audio resemble real pours? Audio statistics of real clips against simulated pour-in.

    ucmr-audio-realism                    # -> results/audio_realism.{json,md,png}

Why: the listener and the labeler must work on real sound, and are tested in simulation; that test says
something about real pours only where the simulated sound is statistically like them. For each statistic
of `ucmr_policy.audio.statistics` this reports the nine real recordings (`data_tools.real_pours`) and
simulated water pour-in of each synthesis model (`AudioConfig.pour_model`), clean and through the
"phone" and "kitchen" realism chains (`audio.realism.REALISM_PRESETS`: "phone" combines every nuisance,
its room 1 m away; "kitchen" is the annotated real phone clip's conditions, the phone 0.3 m away in a short
decay), and whether each simulated set lies inside the real clips' range.

Windows. The phone clip is trimmed to the pour: every window. An ESC-50 clip is pouring for part of its
5 s: its loud windows, those above its quietest 0.5 s stretch by `margin_db` (`statistics.loud_windows`).
Simulation: scripted-demonstrator water episodes (`success` outcome, robot performer, reset seeds
`seeds`), the windows whose ground-truth label is pour-in (this is evaluation: the truth selects, nothing
learns from it). A simulated set's value is the median over its episodes of each episode's statistic.
"""

from __future__ import annotations

from data_tools import cli
from data_tools.cli import run_cli

# isort: split

import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

MODELS = ("stationary", "events")
CHAINS = ("clean", "phone", "kitchen")


@dataclass
class AudioRealismConfig:
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3])
    margin_db: float = 10.0  # an ESC-50 window is pouring when this far above the clip's quietest stretch
    out: str = "results/audio_realism"

    def __post_init__(self) -> None:
        if not self.seeds or self.margin_db <= 0:
            raise ValueError("seeds must be non-empty and margin_db positive")


def simulated_pour_in(model: str, seed: int) -> tuple[np.ndarray, np.ndarray, int]:
    """One scripted successful water episode's audio, its pour-in window mask (truth) and sample rate."""
    from ucmr_policy.audio.labels import POUR_IN
    from ucmr_policy.audio.synthesis import AudioConfig, PouringSynth
    from ucmr_policy.constants import OBS_AUDIO
    from ucmr_policy.envs.demonstrator import ScriptedPourer
    from ucmr_policy.envs.pouring_env import PouringEnv

    env = PouringEnv(task="water", render_mode=None, observe_pixels=False, action_mode="continuous")
    # The env builds the default synthesiser; this swaps in the asked model (reset reseeds it).
    env.synth = PouringSynth(AudioConfig(sample_rate=env.sample_rate, pour_model=model), np.random.default_rng(0))
    obs, _ = env.reset(seed=seed, options={"performer": "robot"})
    driver = ScriptedPourer(env, np.random.default_rng(seed), "success")
    audio, labels = [], []
    while True:
        obs, _, term, trunc, info = env.step(driver.act())
        audio.append(obs[OBS_AUDIO])
        labels.append(info["audio_label"])
        if term or trunc or driver.done:
            break
    env.close()
    return np.concatenate(audio), np.array(labels) == POUR_IN, env.sample_rate


def _summary(values: list[dict]) -> dict:
    from ucmr_policy.audio.statistics import STATISTIC_NAMES

    return {name: float(np.median([v[name] for v in values])) for name in STATISTIC_NAMES}


def run(cfg: AudioRealismConfig, argv: list[str]) -> dict:
    from data_tools.real_pours import load_real_pours
    from ucmr_policy.audio import statistics
    from ucmr_policy.audio.realism import realism_preset
    from ucmr_policy.audio.statistics import STATISTIC_NAMES

    real, examples = {}, {}
    for clip in load_real_pours(statistics.ANALYSIS_RATE):
        selected = None if clip.trimmed else statistics.loud_windows(clip.samples, cfg.margin_db)
        real[clip.name] = statistics.recording_statistics(clip.samples, clip.sample_rate, selected)
        if clip.trimmed:
            examples["real: " + clip.name] = clip.samples
    ranges = {n: [min(r[n] for r in real.values()), max(r[n] for r in real.values())] for n in STATISTIC_NAMES}
    simulated = {}
    for model in MODELS:
        per_chain = {chain: [] for chain in CHAINS}
        for seed in cfg.seeds:
            audio, selected, rate = simulated_pour_in(model, seed)
            for chain in CHAINS:
                heard = realism_preset(chain).apply(audio, rate, np.random.default_rng(seed))
                per_chain[chain].append(statistics.recording_statistics(heard, rate, selected))
            if seed == cfg.seeds[0]:
                examples[f"simulated: {model}"] = _pour_in_stretch(audio, selected, rate)
        for chain, values in per_chain.items():
            value = _summary(values)
            simulated[f"{model}/{chain}"] = {
                "value": value,
                "episodes": values,
                "inside_real_range": {n: bool(ranges[n][0] <= value[n] <= ranges[n][1]) for n in STATISTIC_NAMES},
            }
    report = {
        "command": cli.command_line("ucmr-audio-realism", argv),
        "chains": {chain: asdict(realism_preset(chain)) for chain in CHAINS},
        "statistics": list(STATISTIC_NAMES),
        "seeds": cfg.seeds,
        "margin_db": cfg.margin_db,
        "real": real,
        "real_range": ranges,
        "simulated": simulated,
    }
    report = cli.write_result(report, cfg.out, markdown)
    figure(report, examples, Path(cfg.out).with_suffix(".png"))
    print(markdown(report))
    return report


def _pour_in_stretch(audio: np.ndarray, selected: np.ndarray, rate: int) -> tuple[np.ndarray, int]:
    """The episode's longest run of pour-in windows, as (samples at `rate`, rate)."""
    from ucmr_policy.constants import window_samples

    n = window_samples(rate)
    best, start = (0, 0), None
    for i, on in enumerate([*selected.tolist(), False]):
        if on and start is None:
            start = i
        elif not on and start is not None:
            best, start = max(best, (i - start, start)), None
    length, first = best
    return audio[first * n : (first + length) * n], rate


def figure(report: dict, examples: dict, path: Path) -> None:
    """Spectrograms of the real phone clip and a simulated pour-in of each model (same duration, same dB scale
    relative to each one's maximum), and the statistics below them."""
    import librosa
    import librosa.display
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ucmr_policy.audio.statistics import ANALYSIS_RATE, analysis_signal

    signals = {}
    for name, item in examples.items():
        samples, rate = item if isinstance(item, tuple) else (item, ANALYSIS_RATE)
        signals[name] = analysis_signal(samples, rate)
    duration = min(len(x) for x in signals.values())
    table_width = 0.5 + 0.3 * len(report["simulated"])  # in spectrogram widths: a column per simulated set
    fig, axes = plt.subplots(1, len(signals) + 1, figsize=(5 * (len(signals) + table_width), 4.5),
                             gridspec_kw={"width_ratios": [1.0] * len(signals) + [table_width]})  # fmt: skip
    for ax, (name, x) in zip(axes, signals.items(), strict=False):
        level = librosa.amplitude_to_db(np.abs(librosa.stft(x[:duration], n_fft=1024, hop_length=256)), ref=np.max)
        librosa.display.specshow(level, sr=ANALYSIS_RATE, hop_length=256, y_axis="log", x_axis="time", ax=ax,
                                 vmin=-70, vmax=0)  # fmt: skip
        ax.set_title(name, fontsize=9)
    rows = [["statistic", "real min..max", *(name.replace("/", "\n") for name in report["simulated"])]]
    for stat in report["statistics"]:
        low, high = report["real_range"][stat]
        cells = [f"{s['value'][stat]:.2f}{'' if s['inside_real_range'][stat] else ' ✗'}"
                 for s in report["simulated"].values()]  # fmt: skip
        rows.append([stat, f"{low:.2f}..{high:.2f}", *cells])
    axes[-1].axis("off")
    table = axes[-1].table(cellText=rows[1:], colLabels=rows[0], loc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(7)
    table.scale(1.0, 1.6)  # room for the two-line column labels
    axes[-1].set_title("median statistic (✗: outside the real range)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def markdown(report: dict) -> str:
    sets = list(report["simulated"])
    lines = [
        "# Audio realism: statistics of real pours and simulated pour-in",
        "",
        f"Real: {len(report['real'])} recordings (the phone clip whole; ESC-50 clips: windows "
        f"{report['margin_db']:g} dB above their quietest 0.5 s). Simulated: water pour-in windows of "
        f"{len(report['seeds'])} scripted successful episodes per set (median over episodes), per synthesis "
        "model / realism chain. ✗: outside the real clips' range.",
        "",
        "| statistic | real min..max | " + " | ".join(sets) + " |",
        "|---|---|" + "--:|" * len(sets),
    ]
    for stat in report["statistics"]:
        low, high = report["real_range"][stat]
        cells = []
        for name in sets:
            s = report["simulated"][name]
            cells.append(f"{s['value'][stat]:.2f}{'' if s['inside_real_range'][stat] else ' ✗'}")
        lines.append(f"| {stat} | {low:.2f}..{high:.2f} | " + " | ".join(cells) + " |")
    inside = [name for name in sets if all(report["simulated"][name]["inside_real_range"].values())]
    lines += ["", "Inside the real range on every statistic: " + (", ".join(inside) if inside else "none") + "."]
    if "chains" in report:
        lines += ["", "| chain | " + " | ".join(f"`{c}`" for c in report["chains"]) + " |",
                  "|---|" + "---|" * len(report["chains"])]  # fmt: skip
        for stage in next(iter(report["chains"].values())):
            lines.append(f"| {stage} | " + " | ".join(str(c[stage]) for c in report["chains"].values()) + " |")
    lines += ["", "| real recording | " + " | ".join(report["statistics"]) + " |",
              "|---|" + "--:|" * len(report["statistics"])]  # fmt: skip
    for name, stats in report["real"].items():
        lines.append(f"| {name} | " + " | ".join(f"{stats[s]:.2f}" for s in report["statistics"]) + " |")
    lines += ["", f"From: `{report['command']}`"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    return run_cli(AudioRealismConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
