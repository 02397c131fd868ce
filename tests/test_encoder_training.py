"""End-to-end: the committed entry point survives a real SIGKILL and continues after its last epoch."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ucmr_policy.encoders.checkpoint import CheckpointManager

REPO = Path(__file__).resolve().parents[1]

TINY = [
    "--config_path",
    "recipes/configs/encoder_cpu.yaml",
    "--dataset.synthetic=true",
    "--dataset.synthetic_cfg.image_size=32",
    "--dataset.synthetic_cfg.episodes_per_performer=6",
    "--dataset.synthetic_cfg.frames_per_episode=10",
    "--dataset.synthetic_cfg.aux_per_performer=20",
    "--model.image_size=32",
    "--model.proj_dim=64",
    "--model.pred_dim=16",
    "--con.epochs=10",
    "--con.batch_size=32",
    "--crom.epochs=1",
    "--crom.batch_size=16",
    "--progress=false",
    "--num_threads=1",
    "--cpu=true",
]


def _start(out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "recipes/train_encoder.py", *TINY, f"--output_dir={out}"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_sigkill_then_rerun_resumes(tmp_path):
    out = tmp_path / "run"
    ckpts = CheckpointManager(out)
    proc = _start(out)
    deadline = time.time() + 240
    while ckpts.find() is None and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[0][-3000:]  # still training when we kill it
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    done = ckpts.load_state(ckpts.find())
    assert done["stage"] == "con" and 1 <= done["epoch"] < 10
    rerun = _start(out)
    log = rerun.communicate(timeout=300)[0]
    assert rerun.returncode == 0, log[-3000:]
    assert f"resuming after con epoch {done['epoch']}" in log
    history = json.loads((out / "history.json").read_text())
    assert [(h["stage"], h["epoch"]) for h in history] == [("con", e) for e in range(1, 11)] + [("crom", 1)]
    assert (out / "encoder/model.safetensors").is_file()
