"""`ucmr-ec2` end to end at toy size: demos, EC² and R3M pre-training, few-shot BC, the table, resume."""

import dataclasses
import json

import numpy as np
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
        tasks=["reach-v3"], demo_counts=[1, 2], instructions=["language", "video"],
        representations=["ec2", "r3m", "bcz"], seeds=1, pretrain_demos=2, horizon=55, image_size=32,
        ec2_config=str(tmp_path / "ec2.yaml"), r3m_steps=1, r3m_batch_size=2, bcz_steps=1, bcz_videos_per_batch=2,
        ucmr_encoder_path=None, bc_steps=4, batch_size=4, eval_every=2,
        eval_episodes=1, work=str(tmp_path / "work"), results_dir=str(tmp_path / "results"), progress=False,
    )  # fmt: skip
    out = ec2_fewshot.run(cfg)
    episodes = ec2_fewshot.load_episodes(tmp_path / "work" / "bc" / "reach-v3")
    assert {ep["task"] for ep in episodes} == {"reach the goal position"}  # the sentence, not the task's name
    assert len(out["runs"]) == 3 * 2 * 2  # representations x instructions x demo counts
    assert set(out["pretrain_wall_s"]) == {"ec2", "r3m", "bcz"}
    run = out["runs"][0]
    assert [e["step"] for e in run["evals"]] == [2, 4] and run["best"] == max(e["success"] for e in run["evals"])
    table = (tmp_path / "results" / "ec2_cpu.md").read_text()
    assert "| reach-v3 | 2 | video |" in table and "48.4 / 41.8" not in table  # no appendix row for 1 or 2 demos
    assert "| ec2 | r3m | bcz |" in table
    assert json.loads((tmp_path / "results" / "ec2_cpu.json").read_text())["summary"] == json.loads(
        json.dumps(out["summary"])
    )

    # an ablation: one cell with EC²'s head on the current frame; its own table is not its own ablation
    ablated = tmp_path / "ablation" / "ec2_cpu.json"
    ec2_fewshot.run(dataclasses.replace(cfg, ec2_history=1, representations=["ec2"], demo_counts=[1],
                                        instructions=["language"], runs_dir=str(tmp_path / "ablation" / "runs"),
                                        results_dir=str(ablated.parent), ablations=[str(ablated)]))  # fmt: skip
    assert json.loads(ablated.read_text())["ablations"] == []
    with_ablation = ec2_fewshot.run(dataclasses.replace(cfg, ablations=[str(ablated), str(tmp_path / "no.json")]))
    assert with_ablation["ablations"][0]["changed"] == {"ec2_history": 1}
    table = (tmp_path / "results" / "ec2_cpu.md").read_text()
    assert "| reach-v3 1 language ec2 |" in table and "no.json`: not run yet" in table

    def no_more_training(*args, **kwargs):
        raise AssertionError("a finished run was run again")

    monkeypatch.setattr(ec2_fewshot, "bc_run", no_more_training)
    assert ec2_fewshot.run(cfg)["summary"] == out["summary"]
    assert set(json.loads((tmp_path / "work" / "runs" / "models.json").read_text())) == {"ec2", "r3m", "bcz"}
    import shutil

    import torch

    from ucmr_policy.fewshot.r3m import R3MEncoder

    shutil.rmtree(tmp_path / "work" / "r3m")  # a lost model trained again: the same seeds give the same model
    assert ec2_fewshot.run(cfg)["summary"] == out["summary"]
    saved = tmp_path / "work" / "r3m" / "encoder"
    other = R3MEncoder.from_pretrained(str(saved))
    with torch.no_grad():
        next(other.parameters()).add_(1e-3)  # a model that is not the one the runs were made with
    other.save_pretrained(str(saved))
    with pytest.raises(ValueError, match=r"the r3m model\(s\) differ from those the runs"):
        ec2_fewshot.run(cfg)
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


def test_a_work_directory_made_with_other_settings_or_without_one_of_them_is_refused(tmp_path):
    cfg = ec2_fewshot.EC2FewShotConfig(work=str(tmp_path / "work"))
    ec2_fewshot.check_protocol(cfg)
    ec2_fewshot.check_protocol(cfg)  # the same protocol: resumes
    with pytest.raises(ValueError, match=r"other settings \(bcz_steps\)"):
        ec2_fewshot.check_protocol(dataclasses.replace(cfg, bcz_steps=cfg.bcz_steps + 1))
    path = tmp_path / "work" / "runs" / "protocol.json"
    saved = json.loads(path.read_text())
    del saved["bcz_steps"]  # a directory made before BC-Z joined the grid: no default is assumed
    path.write_text(json.dumps(saved))
    with pytest.raises(ValueError, match=r"other settings \(bcz_steps\)"):
        ec2_fewshot.check_protocol(cfg)


def test_demo_encodings_are_reused_across_runs_unless_the_instruction_conditions_the_frames():
    """BC-Z's FiLM makes a frame's encoding depend on the instruction: its cache is per prompt."""
    import torch

    from ucmr_policy.fewshot.bcz import BCZConfig, BCZEncoder
    from ucmr_policy.fewshot.r3m import R3MConfig, R3MEncoder

    torch.manual_seed(0)
    demos = [{"frames": np.random.default_rng(0).integers(0, 256, (5, 16, 16, 3), dtype=np.uint8),
              "state": np.zeros((5, 4), np.float32), "action": np.zeros((5, 4), np.float32)}]  # fmt: skip
    encoder = BCZEncoder(BCZConfig(backbone="resnet_small", video_backbone="resnet_small", image_size=16, task_dim=8))
    for gen in encoder.trunk.film.values():  # a trained-like trunk: a fresh one's FiLM is zero
        gen.weight.data.normal_(0, 0.5)
    bcz = ec2_fewshot.make_policy("bcz", encoder, "language", 4, 4, 16).eval()
    bcz.set_instruction(sentence=torch.randn(384))
    first = ec2_fewshot.represent_demos(bcz, demos)[0]
    bcz.set_instruction(sentence=torch.randn(384))
    assert not torch.allclose(first, ec2_fewshot.represent_demos(bcz, demos)[0], atol=1e-4)
    r3m = ec2_fewshot.make_policy("r3m", R3MEncoder(R3MConfig(backbone="resnet_small", image_size=16)), "language",
                                  4, 4, 16).eval()  # fmt: skip
    ec2_fewshot.represent_demos(r3m, demos)
    assert len(demos[0]["encoded"]) == 3  # two BC-Z prompts, one R3M entry for every instruction


def test_ec2_history_sets_how_many_past_frames_the_ec2_head_reads():
    import torch

    from ucmr_policy.fewshot.ec2 import EC2Config, EC2Model

    torch.manual_seed(0)
    model = EC2Model(EC2Config(backbone="resnet_small", image_size=16, frame_dim=16, video_frames=4, max_tokens=2,
                               vocab_size=8, layers=1, heads=2, width=16, kept_frames=2, history=4)).eval()  # fmt: skip
    frames = np.random.default_rng(0).integers(0, 255, (6, 16, 16, 3), dtype=np.uint8)
    changed = frames.copy()
    changed[2] = 255 - changed[2]  # a past frame of frame 3

    def frame3(history: int, video: np.ndarray) -> torch.Tensor:
        policy = ec2_fewshot.make_policy("ec2", model, "language", 4, 4, 16, ec2_history=history).eval()
        policy.set_instruction(sentence=torch.ones(384))
        demo = {"frames": video, "state": np.zeros((6, 4), np.float32), "action": np.zeros((6, 4), np.float32)}
        return ec2_fewshot.represent_demos(policy, [demo])[0][3]

    assert not torch.allclose(frame3(0, frames), frame3(0, changed))  # the model's own 4 frames see frame 2
    assert torch.equal(frame3(1, frames), frame3(1, changed))  # the current frame only
    assert ec2_fewshot.make_policy("ec2", model, "language", 4, 4, 16, ec2_history=1).config.history == 1
