"""R3M tests: time-contrastive ordering, toy training, sparsity, language ranking, sampling, save/load, resume."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from safetensors.torch import save_file

from ucmr_policy.encoders import make_encoder
from ucmr_policy.fewshot import r3m
from ucmr_policy.fewshot.r3m import (
    LanguageScore,
    R3MConfig,
    R3MEncoder,
    R3MTrainConfig,
    clip_random_resized_crop,
    language_alignment_loss,
    other_video_indices,
    r3m_loss,
    sample_frame_indices,
    similarity,
    sparsity_penalty,
    time_contrastive_loss,
    train_r3m,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TINY = R3MConfig(backbone="resnet_small", image_size=32, lang_dim=8, lang_hidden=32, lang_layers=2, augment=False)
DIRECTIONS = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def dot_videos(n: int, frames: int = 12, size: int = 32, seed: int = 0) -> torch.Tensor:
    """(n, T, 3, size, size) uint8: a white 4x4 dot moving in a straight line, a random start and heading per video."""
    g = torch.Generator().manual_seed(seed)
    videos = torch.zeros(n, frames, 3, size, size, dtype=torch.uint8)
    start = torch.randint(4, size - 4, (n, 2), generator=g).float()
    angle = torch.rand(n, generator=g) * 2 * torch.pi
    heading = torch.stack([angle.cos(), angle.sin()], dim=1)
    for b in range(n):
        for t in range(frames):
            r, c = (start[b] + 1.5 * t * heading[b]).clamp(2, size - 3).round().long().tolist()
            videos[b, t, :, r - 2 : r + 2, c - 2 : c + 2] = 255
    return videos


# ---------------------------------------------------------------- the loss pieces
@pytest.mark.parametrize("kind", ["l2", "squared_l2", "cosine"])
def test_time_contrastive_loss_prefers_the_temporally_closer_frame(kind):
    g = torch.Generator().manual_seed(0)
    z_i = torch.randn(16, 8, generator=g)
    near = z_i + 0.1 * torch.randn(16, 8, generator=g)
    far = z_i + 1.5 * torch.randn(16, 8, generator=g)
    negatives = torch.randn(16, 3, 8, generator=g) * 2
    right = time_contrastive_loss(z_i, near, far, negatives, kind)
    assert right < time_contrastive_loss(z_i, far, near, negatives, kind)
    # the other videos' frames are negatives too: moving them onto the anchor raises the loss
    assert right < time_contrastive_loss(z_i, near, far, z_i[:, None].expand(-1, 3, -1), kind)


def test_similarity_is_what_the_config_says():
    a, b = torch.zeros(1, 4), torch.tensor([[3.0, 4.0, 0.0, 0.0]])
    assert similarity(a, b, "l2").item() == -5.0  # R3M's code
    assert similarity(a, b, "squared_l2").item() == -25.0  # the appendix's Eq. 2
    with pytest.raises(ValueError, match="similarity"):
        similarity(a, b, "dot")


def test_sparsity_penalty_is_weighted_mean_l1_plus_mean_l2_norm():
    z = torch.tensor([[3.0, -4.0], [0.0, 1.0]])
    # mean ‖z‖₁ = (7 + 1) / 2 = 4, mean ‖z‖₂ = (5 + 1) / 2 = 3
    assert sparsity_penalty(z, 1.0, 0.0).item() == pytest.approx(4.0)
    assert sparsity_penalty(z, 0.0, 1.0).item() == pytest.approx(3.0)
    assert sparsity_penalty(z, 0.5, 2.0).item() == pytest.approx(0.5 * 4 + 2 * 3)
    z.requires_grad_(True)
    sparsity_penalty(z, 1.0, 0.0).backward()
    assert torch.equal(z.grad, torch.sign(z.detach()) / 2)  # L1 pulls every coordinate toward 0


def test_frame_indices_are_ordered_inside_the_clip_and_short_videos_fail():
    idx = sample_frame_indices(500, 30, torch.Generator().manual_seed(0), clip_margin=0.2)
    z0, i, j, k = idx.unbind(1)
    assert ((z0 < i) & (i < j) & (j < k) & (k < 30)).all()
    assert z0.max() <= 6 and z0.min() == 0  # clip start in the first 20 %
    assert len(set(i.tolist())) > 5 and len(set(k.tolist())) > 5  # not a fixed pattern
    assert (sample_frame_indices(50, 4) == torch.tensor([0, 1, 2, 3])).all()
    with pytest.raises(ValueError, match="video of 3 frames is too short"):
        sample_frame_indices(2, 3)


def test_negatives_come_from_other_videos_only():
    other = other_video_indices(5, 4, torch.Generator().manual_seed(0))
    for b, row in enumerate(other.tolist()):
        assert b not in row and len(set(row)) == 4
    with pytest.raises(ValueError, match="batch of >= 4 videos"):
        other_video_indices(3, 3)


def test_clip_crop_uses_one_box_for_all_frames_of_a_clip():
    frame = torch.rand(1, 1, 3, 16, 16).expand(2, 3, -1, -1, -1)
    out = clip_random_resized_crop(frame, 8, (0.2, 0.5), torch.Generator().manual_seed(0))
    assert out.shape == (2, 3, 3, 8, 8)
    assert torch.equal(out[0, 0], out[0, 2]) and torch.equal(out[1, 0], out[1, 1])  # same box in a clip
    assert not torch.allclose(out[0, 0], out[1, 0])  # another box in another clip
    again = clip_random_resized_crop(frame, 8, (0.2, 0.5), torch.Generator().manual_seed(0))
    assert torch.equal(out, again)  # the boxes come from the generator (resumable runs)


# ---------------------------------------------------------------- learning on toy data
def _eval_tcn(model, videos):
    model.eval()
    with torch.no_grad():
        losses = [r3m_loss(model, videos, None, torch.Generator().manual_seed(s))["tcn"] for s in range(5)]
    model.train()
    return torch.stack(losses).mean().item()


def _adjacent_over_far(model, videos, gap=6):
    model.eval()
    with torch.no_grad():
        z = model(videos.flatten(0, 1)).view(*videos.shape[:2], -1)
    model.train()
    adjacent = (z[:, 1:] - z[:, :-1]).norm(dim=-1).mean()
    far = (z[:, gap:] - z[:, :-gap]).norm(dim=-1).mean()
    return (adjacent / far).item()


def test_training_on_moving_dots_lowers_the_loss_and_orders_distances_by_time():
    torch.manual_seed(0)
    model = R3MEncoder(dataclasses.replace(TINY, lang_weight=0.0))
    train_videos, val_videos = dot_videos(32, seed=0), dot_videos(16, seed=1)
    loss_before, ratio_before = _eval_tcn(model, val_videos), _adjacent_over_far(model, val_videos)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    for step in range(40):
        g = torch.Generator().manual_seed(step)
        parts = r3m_loss(model, train_videos[torch.randperm(32, generator=g)[:8]], None, g)
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    loss_after, ratio_after = _eval_tcn(model, val_videos), _adjacent_over_far(model, val_videos)
    assert loss_after < 0.8 * loss_before, (loss_before, loss_after)
    # adjacent frames end up much nearer than frames 6 apart, and nearer than at random init
    assert ratio_after < 0.45 and ratio_after < 0.75 * ratio_before, (ratio_before, ratio_after)


def _toy_trajectories(n, g, frames=10):
    """Embeddings of a point moving in one of 4 directions: z_t = (position, small noise); task = direction."""
    task = torch.randint(0, 4, (n,), generator=g)
    t = torch.arange(frames).float()
    pos = torch.randn(n, 1, 2, generator=g) + 0.2 * t[None, :, None] * DIRECTIONS[task][:, None]
    return torch.cat([pos, 0.05 * torch.randn(n, frames, 2, generator=g)], dim=-1), task


def test_language_score_ranks_the_matching_instruction_first_after_training():
    torch.manual_seed(0)
    instructions = torch.randn(4, 8, generator=torch.Generator().manual_seed(5))
    score = LanguageScore(feature_dim=4, lang_dim=8, hidden=64, layers=2)
    z_val, task_val = _toy_trajectories(200, torch.Generator().manual_seed(99))

    def ranking_accuracy():
        with torch.no_grad():
            s = [score(z_val[:, 0], z_val[:, -1], instructions[c].expand(200, -1)) for c in range(4)]
        return (torch.stack(s, 1).argmax(1) == task_val).float().mean().item()

    before = ranking_accuracy()
    optimizer = torch.optim.Adam(score.parameters(), lr=3e-3)
    for step in range(150):
        g = torch.Generator().manual_seed(step)
        z, task = _toy_trajectories(32, g)
        z_0, _, z_j, z_k = z[torch.arange(32)[:, None], sample_frame_indices(32, 10, g)].unbind(1)
        other = other_video_indices(32, 3, g)
        loss = language_alignment_loss(score, z_0, z_j, z_k, instructions[task], z_0[other], z_k[other])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert before < 0.5 and ranking_accuracy() > 0.9, (before, ranking_accuracy())
    with torch.no_grad():  # and, for its own instruction, progress scores above less progress
        later = score(z_val[:, 0], z_val[:, -1], instructions[task_val])
        earlier = score(z_val[:, 0], z_val[:, 2], instructions[task_val])
    assert (later > earlier).float().mean() > 0.9


def test_language_alignment_loss_is_eq3():
    """With a fixed score G = <z_t - z_0, l>: -log e^G(0,late) / (e^G(0,late) + e^G(0,early) + Σ e^G(neg))."""
    score = lambda z_0, z_t, lang: ((z_t - z_0) * lang).sum(-1)
    z_0, early, late = torch.zeros(1, 2), torch.tensor([[1.0, 0.0]]), torch.tensor([[3.0, 0.0]])
    lang, neg_0, neg_t = torch.tensor([[1.0, 0.0]]), torch.zeros(1, 2, 2), torch.tensor([[[2.0, 0.0], [0.0, 5.0]]])
    logits = torch.tensor([3.0, 1.0, 2.0, 0.0])
    expected = -logits.log_softmax(0)[0]
    got = language_alignment_loss(score, z_0, early, late, lang, neg_0, neg_t)
    assert got.item() == pytest.approx(expected.item())
    assert got < language_alignment_loss(score, z_0, late, early, lang, neg_0, neg_t)  # later must win


def test_language_loss_masks_videos_without_instruction_and_reaches_the_encoder():
    torch.manual_seed(0)
    model = R3MEncoder(TINY)
    videos, lang = dot_videos(4, frames=6), torch.randn(4, 8)
    parts = r3m_loss(model, videos, lang, torch.Generator().manual_seed(0))
    assert set(parts) == {"loss", "tcn", "lang", "l1", "l2", "tcn_acc"} and parts["lang"] > 0
    expected = parts["tcn"] + parts["lang"] + 1e-5 * (parts["l1"] + parts["l2"])
    assert parts["loss"].item() == pytest.approx(expected.item())
    g = torch.Generator().manual_seed(0)  # r3m_loss draws the frame indices first
    idx = sample_frame_indices(4, 6, g, TINY.clip_margin)
    with torch.no_grad():
        z = model(videos[torch.arange(4)[:, None], idx].flatten(0, 1))  # the 4 sampled frames of each video
    assert parts["l1"].item() == pytest.approx(z.abs().sum(-1).mean().item(), rel=1e-5)
    assert parts["l2"].item() == pytest.approx(z.norm(dim=-1).mean().item(), rel=1e-5)
    parts["lang"].backward()
    assert model.trunk.stem[0].weight.grad.abs().sum() > 0  # Eq. 3 trains the visual encoder too
    score = LanguageScore(2, 1, 4, 1)
    z = torch.randn(3, 2)
    neg = torch.randn(3, 2, 2)
    masked = language_alignment_loss(score, z, z, z + 1, torch.ones(3, 1), neg, neg, torch.tensor([1, 0, 0]))
    alone = language_alignment_loss(score, z[:1], z[:1], z[:1] + 1, torch.ones(1, 1), neg[:1], neg[:1])
    assert masked.item() == pytest.approx(alone.item())


# ---------------------------------------------------------------- encoder interface, weights, config
def test_make_encoder_r3m_interface_and_bad_config():
    enc = make_encoder("r3m", **dataclasses.asdict(TINY)).eval()
    u8 = torch.randint(0, 256, (2, 3, 40, 52), dtype=torch.uint8)
    assert enc(u8).shape == (2, enc.feature_dim) == (2, 256)
    assert torch.allclose(enc(u8), enc(u8.float() / 255), atol=1e-5)
    with pytest.raises(ValueError) as err:
        R3MConfig(backbone="vit", similarity="dot", num_negatives=0, l1_weight=-1)
    for field in ("backbone", "similarity", "num_negatives", "l1_weight"):
        assert field in str(err.value)  # one error names every problem


def test_save_load_identical_outputs(tmp_path):
    torch.manual_seed(0)
    model = R3MEncoder(TINY)
    model(torch.rand(8, 3, 32, 32))  # move BN running stats away from their init
    model.eval()
    model.save_pretrained(tmp_path / "r3m")
    files = sorted(p.name for p in (tmp_path / "r3m").iterdir())
    assert "model.safetensors" in files and not any(f.endswith((".bin", ".pt", ".pth", ".pkl")) for f in files)
    assert json.loads((tmp_path / "r3m/config.json").read_text()) == json.loads(json.dumps(dataclasses.asdict(TINY)))
    loaded = make_encoder("r3m", path=str(tmp_path / "r3m"))
    assert loaded.config == model.config and not loaded.training
    x = torch.randint(0, 256, (3, 3, 48, 48), dtype=torch.uint8)
    z, lang = torch.randn(3, 256), torch.randn(3, 8)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))
        assert torch.equal(model.lang_score(z, z, lang), loaded.lang_score(z, z, lang))


def _as_released_r3m(trunk_state: dict) -> dict:
    """Our trunk's state dict under R3M's release names: module.convnet.<torchvision key>, plus language modules."""
    names = {"stem.0.": "conv1.", "stem.1.": "bn1."}
    out = {}
    for key, value in trunk_state.items():
        for ours, theirs in names.items():
            if key.startswith(ours):
                key = theirs + key.removeprefix(ours)
        out[f"module.convnet.{key}"] = value.clone()
    out["module.lang_rew.0.weight"] = torch.zeros(4, 4)  # R3M's G: not part of the trunk, ignored
    return out


def test_loads_a_local_r3m_state_dict_and_names_a_mismatch(tmp_path):
    torch.manual_seed(1)
    source = R3MEncoder(TINY)
    path = tmp_path / "r3m_release.safetensors"
    save_file(_as_released_r3m(source.trunk.state_dict()), str(path))
    loaded = R3MEncoder(dataclasses.replace(TINY, pretrained_path=str(path))).eval()
    x = torch.rand(2, 3, 32, 32)
    with torch.no_grad():
        assert torch.equal(loaded(x), source.eval()(x))
    broken = _as_released_r3m(source.trunk.state_dict())
    del broken["module.convnet.layer4.0.conv2.weight"]
    broken["module.convnet.conv1.weight"] = torch.zeros(8, 3, 3, 3)
    save_file(broken, str(tmp_path / "broken.safetensors"))
    named = r"does not fit the R3M resnet_small trunk.*missing.*layer4\.0\.conv2.*wrong shape.*stem\.0"
    with pytest.raises(ValueError, match=named):
        R3MEncoder(dataclasses.replace(TINY, pretrained_path=str(tmp_path / "broken.safetensors")))
    with pytest.raises(FileNotFoundError):
        R3MEncoder(dataclasses.replace(TINY, pretrained_path=str(tmp_path / "missing.pt")))


# ---------------------------------------------------------------- the training loop
def test_train_loop_resumes_to_the_uninterrupted_result(tmp_path, monkeypatch):
    videos, lang = dot_videos(6, frames=6, size=24), torch.randn(6, 8)
    seen, loss_fn = [], r3m.r3m_loss

    def recording_loss(model, batch, batch_lang, generator):
        seen.append(batch_lang.sum().item())
        return loss_fn(model, batch, batch_lang, generator)

    monkeypatch.setattr(r3m, "r3m_loss", recording_loss)
    base = R3MTrainConfig(model=TINY, steps=4, batch_size=4, lr=1e-3, save_every=2, progress=False)
    straight, history = train_r3m(dataclasses.replace(base, output_dir=str(tmp_path / "a")), videos, lang)
    assert [row["step"] for row in history] == [2, 4]
    assert len(set(seen)) == 4  # every step draws its own batch
    train_r3m(dataclasses.replace(base, steps=2, output_dir=str(tmp_path / "b")), videos, lang)
    resumed, _ = train_r3m(dataclasses.replace(base, output_dir=str(tmp_path / "b")), videos, lang)
    for (name, a), b in zip(straight.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), name
    assert (tmp_path / "b/encoder/model.safetensors").is_file()
    with pytest.raises(ValueError, match="different lr"):
        train_r3m(dataclasses.replace(base, lr=1e-2, output_dir=str(tmp_path / "b")), videos, lang)
    with pytest.raises(ValueError, match="batch_size 2 leaves fewer than num_negatives=3"):
        dataclasses.replace(base, batch_size=2)
