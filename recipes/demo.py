"""`make demo`: roll out the scripted demonstrators in every task and show what the world does.

Writes to --out: report.md and report.json (success rates, volumes, audio-label shares per task
and performer), contact_sheet.png (frames of one episode per task and performer, with the
spectrogram of its sound underneath), and pour_<task>.wav (the sound of one robot episode).
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.io import wavfile
from tqdm import tqdm

import ucmr_policy  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from ucmr_policy.constants import DEFAULT_IMAGE_SIZE, FPS, LABEL_NAMES, OBS_PIXELS, OUTCOMES, PERFORMERS, TASK_NAMES
from ucmr_policy.envs.demonstrator import ScriptedPourer
from ucmr_policy.envs.pouring_env import PouringEnv


def rollout(env: PouringEnv, seed: int, outcome: str, keep_media: bool) -> dict:
    obs, _ = env.reset(seed=seed)
    demo = ScriptedPourer(env, np.random.default_rng(seed), outcome)
    frames, audio, labels = [obs[OBS_PIXELS]], [], []
    while not demo.done:
        obs, _, term, trunc, info = env.step(demo.act())
        labels.append(info["audio_label"])
        if keep_media:
            frames.append(obs[OBS_PIXELS])
            audio.append(info["audio_chunk"])
        if term or trunc:
            break
    return {"info": info, "frames": frames, "audio": np.concatenate(audio) if audio else None, "labels": labels}


def spectrogram_strip(audio: np.ndarray, sample_rate: int, width: int, height: int) -> np.ndarray:
    """Log-magnitude STFT (0-8 kHz) as an RGB strip, so the sheet shows the sound too."""
    n_fft, hop = 1024, max(len(audio) // width, 1)
    starts = np.arange(0, max(len(audio) - n_fft, 1), hop)[:width]
    window = np.hanning(n_fft)
    spec = np.stack([np.abs(np.fft.rfft(audio[s : s + n_fft] * window, n_fft)) for s in starts], axis=1)
    spec = spec[: int(8000 / (sample_rate / n_fft))][::-1]
    db = 20 * np.log10(spec + 1e-6)
    db = np.clip((db - (db.max() - 70)) / 70, 0, 1)
    rows = np.linspace(0, db.shape[0] - 1, height).astype(int)
    cols = np.linspace(0, db.shape[1] - 1, width).astype(int)
    img = db[rows][:, cols]
    return (np.stack([img, img**2, 0.3 + 0.7 * img], -1) * 255).astype(np.uint8)


@dataclass
class DemoConfig:
    out: str = "outputs/demo"
    episodes: int = 4  # per task, performer and outcome
    image_size: int = DEFAULT_IMAGE_SIZE


def run(cfg: DemoConfig) -> dict:
    """Roll out every task, performer and outcome; write the report, contact sheet and sounds."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)

    report: dict = {}
    rows = []
    sheet_rows = []
    jobs = [(t, p, o) for t in TASK_NAMES for p in PERFORMERS for o in OUTCOMES]
    for task, performer, outcome in tqdm(jobs, desc="rollouts"):
        env = PouringEnv(task=task, performer=performer, action_mode="continuous", image_size=cfg.image_size)
        results = [
            rollout(env, seed, outcome, keep_media=(seed == 0 and outcome == "success")) for seed in range(cfg.episodes)
        ]
        infos = [r["info"] for r in results]
        labels = np.concatenate([r["labels"] for r in results])
        entry = {
            "success_rate": float(np.mean([i["is_success"] for i in infos])),
            "in_target_ml": float(np.mean([i["in_target_ml"] for i in infos])),
            "spilled_ml": float(np.mean([i["spilled_ml"] for i in infos])),
            "target_ml": float(infos[0]["target_ml"]),
            "ticks": float(np.mean([len(r["labels"]) for r in results])),
            "label_share": {n: float(np.mean(labels == k)) for k, n in enumerate(LABEL_NAMES)},
        }
        report[f"{task}/{performer}/{outcome}"] = entry
        shares = " / ".join(f"{entry['label_share'][n]:.0%}" for n in LABEL_NAMES)
        rows.append(
            f"| {task} | {performer} | {outcome} | {entry['success_rate']:.0%} | "
            f"{entry['in_target_ml']:.1f} | {entry['spilled_ml']:.1f} | {entry['target_ml']:.0f} | "
            f"{entry['ticks']:.0f} | {shares} |"
        )
        media = results[0]
        if media["audio"] is not None:
            frames = media["frames"]
            picks = np.linspace(0, len(frames) - 1, 8).astype(int)
            strip = np.concatenate([frames[i] for i in picks], axis=1)
            spec = spectrogram_strip(media["audio"], env.sample_rate, strip.shape[1], cfg.image_size // 2)
            sheet_rows.append(np.concatenate([strip, spec], axis=0))
            if performer == "robot":
                wav = np.clip(media["audio"], -1, 1)
                wavfile.write(out / f"pour_{task}.wav", env.sample_rate, (wav * 32767).astype(np.int16))
        env.close()

    from PIL import Image

    Image.fromarray(np.concatenate(sheet_rows, axis=0)).save(out / "contact_sheet.png")
    (out / "report.json").write_text(json.dumps(report, indent=2))
    header = (
        "| task | performer | outcome | success | in cup (ml) | spilled (ml) | target (ml) | "
        "ticks | noise / pour-in / pour-out |\n|---|---|---|---|---|---|---|---|---|\n"
    )
    (out / "report.md").write_text(
        "# Scripted demonstrators in every task\n\n"
        f"{cfg.episodes} seeded episodes per row, {FPS} Hz ticks, labels are the simulator's ground truth.\n"
        "Rows: task, performer, intended outcome. Contact sheet: one successful episode per task and "
        "performer (frames, then the spectrogram 0-8 kHz).\n\n" + header + "\n".join(rows) + "\n"
    )
    print((out / "report.md").read_text())
    print(f"wrote {out}/report.md, report.json, contact_sheet.png, pour_*.wav")
    return report


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(DemoConfig, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
