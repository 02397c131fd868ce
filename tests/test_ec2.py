"""EC²'s speaker, listener and completion LM on toy data small enough for a CPU test."""

import dataclasses

import numpy as np
import pytest
import torch

from ucmr_policy.fewshot.ec2 import (
    EC2Config,
    EC2Model,
    Speaker,
    crop_segment,
)

STEPS = 60
TINY = EC2Config(
    backbone="resnet_small", image_size=16, frame_dim=16, video_frames=6, max_tokens=3, vocab_size=8,
    layers=1, heads=2, width=32, dropout=0.0, kept_frames=3, history=4, language_dim=12,
)  # fmt: skip


def test_the_paper_sized_speaker_has_the_appendix_parameter_count():
    """A.4: 8 layers, 16 heads, width 512, 25.81 M parameters."""
    with torch.device("meta"):  # shapes only, no memory
        n = sum(p.numel() for p in Speaker(EC2Config()).parameters())
    assert abs(n / 25.81e6 - 1) < 0.02


def test_the_speaker_emits_valid_tokens_and_the_game_trains_the_frame_encoder():
    torch.manual_seed(0)
    model = EC2Model(TINY)
    videos = torch.rand(4, TINY.video_frames, 3, 16, 16)
    frames = model.encode_video(videos)
    message = model.speaker(frames)
    assert message.onehot.shape == (4, TINY.max_tokens, TINY.vocab_size)
    assert message.ids.dtype == torch.int64 and ((message.ids >= 0) & (message.ids < TINY.vocab_size)).all()
    assert torch.equal(message.onehot.sum(-1), torch.ones(4, TINY.max_tokens))  # one token per step
    loss, _ = model.referential_loss(frames)
    loss.backward()
    stem = model.frame_encoder.backbone.stem[0].weight
    assert stem.grad is not None and stem.grad.abs().sum() > 0
    first_token = model.speaker.token_embedding.weight  # reached only through the straight-through tokens
    assert first_token.grad is not None and first_token.grad.abs().sum() > 0


def test_the_argmax_message_is_deterministic_and_sampling_is_not():
    torch.manual_seed(0)
    model = EC2Model(dataclasses.replace(TINY, vocab_size=64, max_tokens=6)).eval()
    frames = torch.randn(8, TINY.video_frames, TINY.frame_dim)
    assert torch.equal(model.message(frames).ids, model.message(frames).ids)
    samples = {tuple(model.speaker(frames).ids.flatten().tolist()) for _ in range(4)}
    assert len(samples) > 1


def test_the_referential_game_is_learned_above_chance():
    """Eight toy videos (fixed random frame features plus noise); chance is 1/8."""
    torch.manual_seed(0)
    cfg = dataclasses.replace(TINY, vocab_size=16, max_tokens=3, listener_temperature=0.2)
    model = EC2Model(cfg)
    prototypes = torch.randn(8, cfg.video_frames, cfg.frame_dim)
    opt = torch.optim.Adam([*model.speaker.parameters(), *model.listener.parameters()], lr=3e-3)
    for _ in range(STEPS):
        frames = prototypes + 0.1 * torch.randn_like(prototypes)
        loss, _ = model.referential_loss(frames)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        logits = model.listener.scores(model.message(prototypes), prototypes)
    accuracy = (logits.argmax(-1) == torch.arange(8)).float().mean().item()
    assert accuracy >= 0.5


def test_masked_completion_loss_falls_on_predictable_trajectories():
    """Slowly drifting trajectories: the cropped segment follows from the kept latents; a model that
    ignored them could do no better than their variance (~1)."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = dataclasses.replace(TINY, video_frames=8, kept_frames=4, frame_dim=8)
    model = EC2Model(cfg)
    t = torch.linspace(-1, 1, cfg.video_frames)[None, :, None]

    def batch(n=32):
        return torch.randn(n, 1, cfg.frame_dim) + 0.3 * torch.randn(n, 1, cfg.frame_dim) * t

    sentence = torch.zeros(32, cfg.language_dim)
    opt = torch.optim.Adam(model.lm.parameters(), lr=3e-3)
    losses = []
    for _ in range(120):
        loss = model.completion_loss(batch(), sentence, "language", rng)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    unconditional = batch(256).var().item()
    assert np.mean(losses[-20:]) < 0.2 * np.mean(losses[:5])
    assert np.mean(losses[-20:]) < 0.2 * unconditional


def test_the_embodied_representation_reads_the_prompt_and_the_history():
    torch.manual_seed(0)
    model = EC2Model(TINY).eval()
    history = torch.randn(2, TINY.history, TINY.frame_dim)
    sentence = torch.randn(2, TINY.language_dim)
    m = model.lm.represent(sentence, "language", history)
    assert m.shape == (2, TINY.width)
    assert not torch.allclose(m, model.lm.represent(-sentence, "language", history))
    assert not torch.allclose(m, model.lm.represent(sentence, "language", history.flip(1)))


def test_bad_prompts_and_short_videos_get_named_errors():
    model = EC2Model(TINY)
    with pytest.raises(ValueError, match="prompt kind"):
        model.lm.prompt_tokens(torch.zeros(1, TINY.language_dim), "gesture")
    with pytest.raises(ValueError, match=r"\(B, 12\) sentence embedding"):
        model.lm.prompt_tokens(torch.zeros(1, 5), "language")
    with pytest.raises(TypeError, match="speaker Message"):
        model.lm.prompt_tokens(torch.zeros(1, TINY.language_dim), "emergent")
    with pytest.raises(ValueError, match="6-frame videos, got 5"):
        model.referential_loss(torch.zeros(2, 5, TINY.frame_dim))
    with pytest.raises(ValueError, match="width 30 must be divisible by heads 4; vocab_size"):
        EC2Config(width=30, heads=4, vocab_size=1)


def test_completion_crops_one_contiguous_segment():
    rng = np.random.default_rng(0)
    for _ in range(20):
        kept, cropped = crop_segment(20, 10, rng)
        assert len(kept) == 10 and (np.diff(cropped) == 1).all() and not set(kept) & set(cropped)


def test_save_then_load_gives_identical_outputs(tmp_path):
    torch.manual_seed(0)
    model = EC2Model(TINY).eval()
    model.save_pretrained(tmp_path / "ec2")
    loaded = EC2Model.load(tmp_path / "ec2").eval()
    videos = torch.rand(2, TINY.video_frames, 3, 16, 16)
    frames = model.encode_video(videos)
    assert torch.equal(frames, loaded.encode_video(videos))
    assert torch.equal(model.message(frames).ids, loaded.message(frames).ids)
    sentence = torch.randn(2, TINY.language_dim)
    assert torch.equal(model.lm.represent(sentence, "language", frames[:, :4]),
                       loaded.lm.represent(sentence, "language", frames[:, :4]))  # fmt: skip
    with pytest.raises(FileNotFoundError, match="no EC2 model"):
        EC2Model.load(tmp_path / "missing")


def test_pretraining_resumes_after_a_kill_and_refuses_short_videos(tmp_path):
    """A run killed mid-stage and started again ends with the same model as one uninterrupted run."""
    from ucmr_policy.fewshot.ec2_train import EC2TrainConfig, EC2Trainer, StageConfig

    sentences = torch.randn(6, TINY.language_dim)
    videos = [torch.randint(0, 256, (TINY.video_frames + i, 3, 16, 16), dtype=torch.uint8) for i in range(6)]

    def cfg(out, game_steps):
        return EC2TrainConfig(
            model=TINY, game=StageConfig(steps=game_steps, batch_size=4, checkpoint_every=2),
            completion=StageConfig(steps=2, batch_size=4, lr=1e-4, checkpoint_every=2),
            prompt="both", output_dir=str(out), progress=False,
        )  # fmt: skip

    straight = EC2Trainer(cfg(tmp_path / "a", 4), videos, sentences).train()
    killed = EC2Trainer(cfg(tmp_path / "b", 4), videos, sentences)
    real_step, calls = killed._step, []

    def dies_at_the_fourth_step(stage, rng, step):
        calls.append(stage)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real_step(stage, rng, step)

    killed._step = dies_at_the_fourth_step
    with pytest.raises(KeyboardInterrupt):
        killed.train()  # killed in the game's 4th step: the checkpoint holds step 2
    resumed = EC2Trainer(cfg(tmp_path / "b", 4), videos, sentences).train()
    for (name, a), (_, b) in zip(straight.state_dict().items(), resumed.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    with pytest.raises(ValueError, match="prompt='both' needs one sentence embedding per video"):
        EC2Trainer(cfg(tmp_path / "d", 2), videos)
    assert EC2Model.load(tmp_path / "b" / "model").config == TINY
    with pytest.raises(ValueError, match=r"shorter than the 6-frame window \(index, frames\): \[\(0, 5\)\]"):
        EC2Trainer(cfg(tmp_path / "c", 2), [videos[0][:5], *videos[1:]], sentences)


def test_the_frame_encoder_is_available_by_name_and_loads_from_a_saved_model(tmp_path):
    from ucmr_policy.encoders import available_encoders, make_encoder
    from ucmr_policy.fewshot import bcz, r3m  # noqa: F401  (importing a second-paper encoder registers it)

    assert {"ec2", "r3m", "bcz"} <= set(available_encoders())
    torch.manual_seed(0)
    model = EC2Model(TINY).eval()
    model.save_pretrained(tmp_path / "ec2")
    images = torch.randint(0, 256, (3, 3, 16, 16), dtype=torch.uint8)
    frames = make_encoder("ec2", path=str(tmp_path / "ec2")).eval()(images)
    assert frames.shape == (3, TINY.frame_dim) and torch.equal(frames, model.frame_encoder(images))


def test_the_game_report_tells_a_message_naming_the_task_from_one_naming_the_video():
    """Six videos of two tasks; the listener's scores are written out by hand."""
    from ucmr_policy.fewshot.ec2_train import game_report

    groups = ["a", "a", "a", "b", "b", "b"]
    ids = torch.arange(6)[:, None].repeat(1, 3)
    exact = game_report(torch.eye(6), ids, groups)
    assert exact["video_accuracy"] == 1 and exact["group_accuracy"] == 1 and exact["distinct_messages"] == 6
    # every message picks the first video of its own task: the task is known, the video is not
    by_task = torch.zeros(6, 6)
    by_task[:3, 0] = by_task[3:, 3] = 1
    task_ids = torch.tensor([[0, 0], [0, 0], [0, 0], [1, 1], [1, 1], [1, 1]])
    named = game_report(by_task, task_ids, groups)
    assert named["video_accuracy"] == pytest.approx(2 / 6) and named["group_accuracy"] == 1
    assert named["group_only_accuracy"] == pytest.approx(1 / 3) and named["distinct_messages"] == 2
    with pytest.raises(ValueError, match="6 groups need"):
        game_report(torch.eye(5), ids, groups)


def test_the_referential_game_report_reads_the_model_in_eval_mode_and_restores_its_mode():
    from ucmr_policy.fewshot.ec2_train import referential_game_report

    torch.manual_seed(0)
    model = EC2Model(dataclasses.replace(TINY, vocab_size=16, max_tokens=3, dropout=0.5)).train()
    videos = [torch.randint(0, 255, (TINY.video_frames + k, 3, 16, 16), dtype=torch.uint8) for k in range(4)]
    first = referential_game_report(model, videos, [0, 0, 1, 1])
    assert model.training
    assert referential_game_report(model, videos, [0, 0, 1, 1]) == first  # argmax messages; dropout (0.5) is off
    assert first["videos"] == 4 and first["groups"] == 2 and 1 <= first["distinct_messages"] <= 4
