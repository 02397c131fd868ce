"""`ucmr-ec2` end to end at toy size: demos, EC² and R3M pre-training, few-shot BC, the table, resume."""

import dataclasses
import json

import pytest

pytest.importorskip("metaworld", reason="MetaWorld is installed by the Makefile (pip --no-deps)")

from recipes import ec2_fewshot  # noqa: E402

TINY_EC2 = """model:
  backbone: resnet_small
  image_size: 32
  frame_dim: 16
  video_frames: 6
  max_tokens: 2
  vocab_size: 8
  layers: 1
  heads: 2
  width: 16
  kept_frames: 3
  history: 3
game: {steps: 2, batch_size: 2, checkpoint_every: 2}
completion: {steps: 2, batch_size: 2, checkpoint_every: 2}
"""


def test_the_recipe_runs_every_stage_writes_the_table_and_skips_finished_runs(tmp_path, monkeypatch):
    (tmp_path / "ec2.yaml").write_text(TINY_EC2)
    cfg = ec2_fewshot.EC2FewShotConfig(
        tasks=["reach-v3"], demo_counts=[1, 2], instructions=["language", "video"], representations=["ec2", "r3m"],
        seeds=1, pretrain_demos=2, horizon=55, image_size=32, ec2_config=str(tmp_path / "ec2.yaml"),
        r3m_steps=1, r3m_batch_size=2, ucmr_encoder_path=None, bc_steps=4, batch_size=4, eval_every=2,
        eval_episodes=1, work=str(tmp_path / "work"), results_dir=str(tmp_path / "results"), progress=False,
    )  # fmt: skip
    out = ec2_fewshot.run(cfg)
    episodes = ec2_fewshot.load_episodes(tmp_path / "work" / "bc" / "reach-v3")
    assert {ep["task"] for ep in episodes} == {"reach the goal position"}  # the sentence, not the task's name
    assert len(out["runs"]) == 2 * 2 * 2  # representations x instructions x demo counts
    run = out["runs"][0]
    assert [e["step"] for e in run["evals"]] == [2, 4] and run["best"] == max(e["success"] for e in run["evals"])
    table = (tmp_path / "results" / "ec2_cpu.md").read_text()
    assert "| reach-v3 | 2 | video |" in table and "48.4 / 41.8" not in table  # no appendix row for 1 or 2 demos
    assert json.loads((tmp_path / "results" / "ec2_cpu.json").read_text())["summary"] == json.loads(
        json.dumps(out["summary"])
    )

    def no_more_training(*args, **kwargs):
        raise AssertionError("a finished run was run again")

    monkeypatch.setattr(ec2_fewshot, "bc_run", no_more_training)
    assert ec2_fewshot.run(cfg)["summary"] == out["summary"]
    with pytest.raises(ValueError, match=r"other settings \(bc_steps, lr\)"):  # finished runs mean these settings
        ec2_fewshot.run(dataclasses.replace(cfg, bc_steps=8, lr=0.01))


def test_bad_config_names_every_problem():
    with pytest.raises(ValueError, match="unknown representations.*clip.*demo_counts must be positive"):
        ec2_fewshot.EC2FewShotConfig(representations=["clip"], demo_counts=[0])


def test_demo_windows_are_what_select_action_sees():
    """Frame t with the history - 1 frames before it; the first frame repeated at an episode's start."""
    import torch

    w = ec2_fewshot.windows(torch.arange(5.0)[:, None], 3)[:, :, 0]
    assert w.tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [1, 2, 3], [2, 3, 4]]
