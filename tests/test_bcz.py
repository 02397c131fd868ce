"""BC-Z tests: FiLM placement and identity init, task encoders, subsampling, losses, learning, save/load, config."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from safetensors.torch import save_file
from torchvision.models import resnet18

from ucmr_policy.encoders import make_encoder
from ucmr_policy.encoders.bcz import (
    BCZConfig,
    BCZEncoder,
    BCZPolicy,
    FiLMResNet,
    language_regression_loss,
)
from ucmr_policy.encoders.clips import subsample_keep_ends

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TINY = BCZConfig(
    backbone="resnet_small",
    video_backbone="resnet_small",
    image_size=32,
    task_dim=16,
    lang_dim=8,
    video_frames=6,
    video_hidden=16,
    proprio_dim=3,
    action_dim=2,
    hidden_sizes=(32, 32),
)


def _randomise_film(trunk: FiLMResNet, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    for gen in trunk.film.values():
        gen.weight.data = 0.3 * torch.randn(gen.weight.shape, generator=g)


# ---------------------------------------------------------------- FiLM
def test_film_changes_features_with_the_task_and_starts_as_the_plain_trunk():
    torch.manual_seed(0)
    trunk = FiLMResNet("resnet_small", task_dim=16).eval()
    x, task_a, task_b = torch.randn(2, 3, 32, 32), torch.randn(2, 16), torch.randn(2, 16)
    with torch.no_grad():
        plain = trunk(x)
        assert torch.equal(trunk(x, task_a), plain)  # zero-initialised generators: identity FiLM
        _randomise_film(trunk)
        a, b = trunk(x, task_a), trunk(x, task_b)
    assert not torch.allclose(a, plain, atol=1e-3) and not torch.allclose(a, b, atol=1e-3)
    assert torch.equal(a, trunk(x, task_a))  # deterministic in the task


def test_zero_film_resnet18_is_torchvisions_resnet18(tmp_path):
    ref = resnet18(weights=None).eval()
    path = tmp_path / "resnet18.safetensors"
    save_file(ref.state_dict(), str(path))
    enc = BCZEncoder(dataclasses.replace(TINY, backbone="resnet18", pretrained_path=str(path))).eval()
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        body = torch.nn.Sequential(*list(ref.children())[:-1])  # everything but fc
        expected = torch.flatten(body(x), 1)
        assert torch.allclose(enc.encode(x, torch.randn(2, 16)), expected, atol=1e-5)
    save_file({k: v for k, v in ref.state_dict().items() if "layer3" not in k}, str(tmp_path / "bad.safetensors"))
    with pytest.raises(ValueError, match=r"does not fit the FiLM trunk: missing \['layer3"):
        BCZEncoder(dataclasses.replace(TINY, backbone="resnet18", pretrained_path=str(tmp_path / "bad.safetensors")))


def _block_io(trunk, x, task):
    """Input and output of layer1's first block (no downsample there: identity = its input)."""
    seen = {}
    hook = trunk.layer1[0].register_forward_hook(lambda m, args, out: seen.update(x=args[0], out=out))
    with torch.no_grad():
        trunk(x, task)
    hook.remove()
    return seen["x"], seen["out"]


def test_film_sits_after_the_last_bn_and_before_the_residual_add():
    torch.manual_seed(0)
    trunk = FiLMResNet("resnet_small", task_dim=4).eval()
    block, width = trunk.layer1[0], 32
    assert block.downsample is None
    block.bn2.bias.data.fill_(0.5)  # a FiLM placed before bn2 would leave this shift in the branch
    x, task = torch.randn(2, 3, 32, 32), torch.randn(2, 4)
    gen = trunk.film["layer1"]  # output: (blocks=1, 2, width), γ first
    block_in, block_out = _block_io(trunk, x, task)
    assert not torch.allclose(block_out, torch.relu(block_in))  # γ = β = 0: the residual branch is on
    gen.bias.data[:width] = -1.0  # γ = -1: (1 + γ) · x = 0 kills the branch
    block_in, block_out = _block_io(trunk, x, task)
    assert torch.allclose(block_out, torch.relu(block_in))  # relu(0 + identity): after BN, before add/ReLU
    gen.bias.data[width:] = 0.25  # β shifts the (zeroed) branch before the add
    block_in, block_out = _block_io(trunk, x, task)
    assert torch.allclose(block_out, torch.relu(block_in + 0.25))


def test_generators_are_one_linear_per_enabled_block_layer():
    trunk = FiLMResNet("resnet18", task_dim=16, film_layers=(True, False, True, True))
    assert sorted(trunk.film) == ["layer1", "layer3", "layer4"]
    assert trunk.film["layer1"].out_features == 2 * 2 * 64 and trunk.film["layer4"].out_features == 2 * 2 * 512
    assert all(g.weight.abs().sum() == 0 and g.bias.abs().sum() == 0 for g in trunk.film.values())


# ---------------------------------------------------------------- task encoders
def test_subsample_keeps_first_and_last_frames_sorted_and_short_videos_fail():
    rng = np.random.default_rng(0)
    for num_frames in (20, 21, 57, 300):
        for idx in (subsample_keep_ends(num_frames, 20, rng), subsample_keep_ends(num_frames, 20)):
            assert len(idx) == 20 and idx[0] == 0 and idx[-1] == num_frames - 1
            assert (np.diff(idx) > 0).all()  # sorted, no repeats
    draws = {tuple(subsample_keep_ends(100, 20, rng)) for _ in range(5)}
    assert len(draws) == 5  # random interior with an rng
    with pytest.raises(ValueError, match="a video of 19 frames is shorter than the 20-frame window"):
        subsample_keep_ends(19, 20, rng)


def test_task_embeddings_from_video_and_language():
    torch.manual_seed(0)
    enc = BCZEncoder(TINY).eval()
    video = torch.randint(0, 256, (3, 9, 3, 24, 24), dtype=torch.uint8)
    z_video = enc.task_from_video(video, np.random.default_rng(0))
    z_lang = enc.task_from_language(torch.randn(3, 8))
    assert z_video.shape == z_lang.shape == (3, 16)
    assert torch.allclose(z_video.norm(dim=-1), torch.ones(3)) and torch.allclose(z_lang.norm(dim=-1), torch.ones(3))
    with pytest.raises(ValueError, match="a video of 5 frames is shorter than the 6-frame window"):
        enc.task_from_video(video[:, :5])
    with pytest.raises(ValueError, match=r"sentence embeddings \(B, 8\)"):
        enc.task_from_language(torch.randn(3, 384))
    # the orthogonal language projection keeps the sentence encoder's cosines (task_dim >= lang_dim)
    lang = torch.randn(2, 8)
    cos = torch.nn.functional.cosine_similarity
    assert torch.allclose(cos(*enc.task_from_language(lang), dim=0), cos(*lang, dim=0), atol=1e-5)


def test_language_regression_is_cosine_distance_with_a_fixed_target():
    z = torch.tensor([[1.0, 0.0], [0.0, 2.0], [3.0, 0.0]], requires_grad=True)
    target = torch.tensor([[2.0, 0.0], [1.0, 0.0], [-1.0, 0.0]], requires_grad=True)
    loss = language_regression_loss(z, target)
    assert loss.item() == pytest.approx((0.0 + 1.0 + 2.0) / 3)
    loss.backward()
    assert target.grad is None and z.grad.abs().sum() > 0


# ---------------------------------------------------------------- policy, losses, learning
def test_policy_head_shape_and_loss_parts():
    torch.manual_seed(0)
    policy = BCZPolicy(TINY)
    linears = [m for m in policy.head if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(256 + 3, 32), (32, 32), (32, 2)]
    images, proprio, actions = torch.rand(4, 3, 32, 32), torch.rand(4, 3), torch.rand(4, 2)
    video, lang = torch.rand(4, 8, 3, 32, 32), torch.randn(4, 8)
    parts = policy.loss(images, proprio, actions, video=video, lang=lang, rng=np.random.default_rng(0))
    assert parts["lang_regression"] > 0 and parts["loss"].item() == pytest.approx(
        (parts["bc"] + parts["lang_regression"]).item()
    )
    parts["loss"].backward()
    assert policy.encoder.video_encoder.frames.stem[0].weight.grad.abs().sum() > 0  # BC + regression reach q(z|w)
    projection = policy.encoder.language_projection.weight
    assert projection.grad is None and not projection.requires_grad  # a frozen target
    trainable = BCZPolicy(dataclasses.replace(TINY, train_language_projection=True))
    assert trainable.encoder.language_projection.weight.requires_grad
    assert policy.encoder.trunk.film["layer4"].weight.grad.abs().sum() > 0  # BC trains the generators
    with pytest.raises(ValueError, match="condition_on='video' needs the video"):
        policy.loss(images, proprio, actions, lang=lang)


def test_policy_learns_task_dependent_actions_only_through_film():
    """The action depends on the task alone (images are noise, proprio zero), so FiLM must carry it."""
    torch.manual_seed(0)
    cfg = dataclasses.replace(TINY, condition_on="language", task_noise_std=0.0, bc_loss="mse")
    policy = BCZPolicy(cfg)
    sentences = torch.randn(2, 8)
    task = torch.arange(8) % 2
    targets = torch.tensor([[1.0, -1.0], [-1.0, 1.0]])
    proprio = torch.zeros(8, 3)
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    for _ in range(40):
        parts = policy.loss(torch.rand(8, 3, 32, 32), proprio, targets[task], lang=sentences[task])
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    policy.eval()
    with torch.no_grad():
        pred = policy(torch.rand(8, 3, 32, 32), proprio, policy.encoder.task_from_language(sentences[task]))
    # a task-blind policy could at best predict (0, 0), an error of 1 per coordinate
    assert (pred - targets[task]).abs().mean() < 0.5, pred


# ---------------------------------------------------------------- save / load, config
def test_save_load_identical_outputs(tmp_path):
    torch.manual_seed(0)
    policy = BCZPolicy(TINY)
    _randomise_film(policy.encoder.trunk)
    policy(torch.rand(4, 3, 32, 32), torch.rand(4, 3), torch.randn(4, 16))  # move BN stats
    policy.eval()
    policy.save_pretrained(tmp_path / "policy")
    policy.encoder.save_pretrained(tmp_path / "encoder")
    files = sorted(p.name for p in (tmp_path / "policy").iterdir())
    assert "model.safetensors" in files and not any(f.endswith((".bin", ".pt", ".pth", ".pkl")) for f in files)
    assert json.loads((tmp_path / "policy/config.json").read_text()) == json.loads(json.dumps(dataclasses.asdict(TINY)))
    loaded = BCZPolicy.from_pretrained(tmp_path / "policy")
    encoder = make_encoder("bcz", path=str(tmp_path / "encoder"))
    assert loaded.config == TINY and encoder.config == TINY and not loaded.training
    images, proprio = torch.randint(0, 256, (3, 3, 40, 40), dtype=torch.uint8), torch.rand(3, 3)
    video, lang = torch.rand(3, 7, 3, 32, 32), torch.randn(3, 8)
    with torch.no_grad():
        task = policy.encoder.task_from_video(video)
        assert torch.equal(task, loaded.encoder.task_from_video(video))
        assert torch.equal(policy.encoder.task_from_language(lang), loaded.encoder.task_from_language(lang))
        assert torch.equal(policy(images, proprio, task), loaded(images, proprio, task))
        assert torch.equal(policy.encoder(images, task), encoder(images, task))


def test_config_lists_every_problem_in_one_error():
    with pytest.raises(ValueError) as err:
        BCZConfig(backbone="resnet50", condition_on="both", bc_loss="l1", video_frames=1, film_layers=(True,))
    for field in ("backbone", "condition_on", "bc_loss", "video_frames", "film_layers"):
        assert field in str(err.value)
