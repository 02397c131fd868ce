"""BC-Z tests: FiLM placement and identity init, task encoders, subsampling, losses, learning, save/load, config."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from torchvision.models import resnet18

from ucmr_policy.encoders import make_encoder
from ucmr_policy.encoders.clips import subsample_keep_ends
from ucmr_policy.fewshot.bcz import (
    BCZConfig,
    BCZEncoder,
    BCZPolicy,
    BCZTrainConfig,
    FiLMResNet,
    language_regression_loss,
    train_bcz,
)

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


# ---------------------------------------------------------------- pre-training
def _demos(n_per_task=2, tasks=2, length=8):
    """Random frames whose first pixel is d in demo d, so a frame or a video names its demo; task t's
    instruction is e_t."""
    videos, states, actions, lang = [], [], [], []
    g = torch.Generator().manual_seed(0)
    for t in range(tasks):
        for k in range(n_per_task):
            d = t * n_per_task + k
            videos.append(torch.randint(0, 256, (length, 3, 32, 32), generator=g, dtype=torch.uint8))
            videos[-1][:, 0, 0, 0] = d
            states.append(torch.full((length, 2 if t else 3), float(t)))  # narrower states are padded
            actions.append(torch.full((length, 2), 0.5 if t else -0.5))
            lang.append(torch.eye(8)[t])
    return videos, states, actions, torch.stack(lang)


def _train_cfg(tmp_path, steps, name="run"):
    return BCZTrainConfig(model=TINY, steps=steps, batch_size=8, videos_per_batch=2, lr=1e-3,
                          output_dir=str(tmp_path / name), save_every=2, progress=False)  # fmt: skip


def test_pretraining_conditions_each_demo_on_another_demo_of_its_task(tmp_path, monkeypatch):
    seen = []
    original = BCZPolicy.loss

    def spy(self, images, proprio, actions, video=None, lang=None, rng=None, generator=None, sample_task=None):
        own = images[:, 0, 0, 0].long()  # the demo each sample comes from
        cond = torch.stack([v[0, 0, 0, 0] for v in video]).long()[sample_task]  # the demo conditioning it
        seen.append((own, cond, lang[sample_task].argmax(-1)))
        return original(self, images, proprio, actions, video, lang, rng, generator, sample_task)

    monkeypatch.setattr(BCZPolicy, "loss", spy)
    train_bcz(_train_cfg(tmp_path, 6), *_demos())
    own, cond, task = (torch.cat(x) for x in zip(*seen))
    assert len(own) == 6 * 8
    assert (own != cond).all()  # never its own video: that would show it the trajectory it imitates
    assert torch.equal(own // 2, cond // 2) and torch.equal(task, own // 2)  # the same task's video and sentence


def test_pretraining_learns_the_tasks_and_a_resumed_run_is_the_uninterrupted_one(tmp_path):
    data = _demos()
    policy, history = train_bcz(dataclasses.replace(_train_cfg(tmp_path, 40), save_every=20, lr=3e-3), *data)
    assert history[-1]["bc"] < 0.25 * history[0]["bc"]
    videos, states, actions, _ = data
    with torch.no_grad():
        policy.eval()
        for d in range(4):  # conditioned on the other demo of its task, it acts as the task's demos do
            z = policy.encoder.task_from_video(videos[d ^ 1][None])
            pred = policy(videos[d], F.pad(states[d], (0, 3 - states[d].shape[1])), z.expand(len(videos[d]), -1))
            assert (pred.sign() == actions[d].sign()).all()
    train_bcz(_train_cfg(tmp_path, 2, "resumed"), *data)  # killed after step 2, then continued
    resumed, _ = train_bcz(_train_cfg(tmp_path, 4, "resumed"), *data)
    straight, _ = train_bcz(_train_cfg(tmp_path, 4, "straight"), *data)
    for (name, a), b in zip(resumed.state_dict().items(), straight.state_dict().values()):
        assert torch.equal(a, b), name
    loaded = BCZEncoder.from_pretrained(str(tmp_path / "straight" / "encoder"))
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(), straight.encoder.state_dict().values()))
    with pytest.raises(ValueError, match="different lr"):
        train_bcz(dataclasses.replace(_train_cfg(tmp_path, 6, "straight"), lr=0.1), *data)
    other_actions = [-a for a in data[2]]
    with pytest.raises(ValueError, match="different training data"):
        train_bcz(_train_cfg(tmp_path, 6, "straight"), data[0], data[1], other_actions, data[3])


def test_a_shared_task_example_conditions_its_samples_as_per_sample_copies_would():
    """`sample_task` encodes each video once; the loss is the one with every sample's own copy."""
    torch.manual_seed(0)
    policy = BCZPolicy(TINY).eval()  # no embedding noise, evenly spaced video frames
    _randomise_film(policy.encoder.trunk)
    videos, lang = [torch.rand(8, 3, 32, 32), torch.rand(10, 3, 32, 32)], torch.randn(2, 8)
    images, proprio, actions = torch.rand(5, 3, 32, 32), torch.randn(5, 3), torch.rand(5, 2)
    sample_task = torch.tensor([1, 0, 1, 1, 0])
    shared = policy.loss(images, proprio, actions, video=videos, lang=lang, sample_task=sample_task)
    copies = policy.loss(images, proprio, actions, video=[videos[i] for i in sample_task], lang=lang[sample_task])
    assert torch.allclose(shared["bc"], copies["bc"], atol=1e-6)


def test_pretraining_input_problems_are_named():
    videos, states, actions, lang = _demos()
    with pytest.raises(ValueError, match="lang"):
        train_bcz(BCZTrainConfig(model=TINY, steps=1), videos, states, actions, lang[:1])
    with pytest.raises(ValueError, match=">= 6 frames"):
        train_bcz(BCZTrainConfig(model=TINY, steps=1), [v[:3] for v in videos], states, actions, lang)
    with pytest.raises(ValueError, match="states of width 5 exceed the model's 3"):
        train_bcz(BCZTrainConfig(model=TINY, steps=1), videos, [torch.zeros(8, 5)] * 4, actions, lang)
    with pytest.raises(ValueError, match=r"lr must be > 0.*videos_per_batch must be in \[1, batch_size=8\], got 9"):
        BCZTrainConfig(model=TINY, batch_size=8, videos_per_batch=9, lr=0)
