"""Encoder tests: mixup, SimSiam, augmentations, interface, save/load, training, resume, bad input."""

from __future__ import annotations

import ast
import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch

from ucmr_policy.constants import HUMAN, ROBOT
from ucmr_policy.encoders import (
    EncoderTrainingSet,
    MixupConfig,
    SimSiamHead,
    TaskPerformerMixup,
    UCMREncoder,
    UCMREncoderConfig,
    make_encoder,
    simsiam_loss,
)
from ucmr_policy.encoders.augment import AugmentConfig, augment_batch
from ucmr_policy.encoders.train import (
    EncoderTrainConfig,
    HoldoutConfig,
    StageConfig,
    Trainer,
    stage_lr,
    train,
)
from ucmr_policy.testing.synthetic_encoder_data import SyntheticEncoderDataConfig, make_synthetic_training_set

REPO = Path(__file__).resolve().parents[1]
TINY_MODEL = UCMREncoderConfig(backbone="resnet_small", image_size=32, proj_dim=64, pred_dim=16)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ---------------------------------------------------------------- Task-Performer Mixup
SLOTS = ((2, 2), (2, 12), (2, 22))  # three places the "stream" patch can be; its slot is the label


def _task_and_aux(n=6, size=32):
    """Task frames: the performer's block (red = human, blue = robot) at the bottom + a green label patch.
    Aux frames: only an other-style performer block in rows 8:14, at a different place in each frame
    (a waving arm), so the pool's per-pixel median is the empty scene."""
    labels = torch.arange(n) % 3
    performer = torch.tensor([HUMAN, ROBOT] * (n // 2))
    task = torch.zeros(n, 3, size, size, dtype=torch.uint8)
    for i in range(n):
        ch = 0 if performer[i] == HUMAN else 2
        task[i, ch, 24:30, 4:28] = 200
        r, c = SLOTS[labels[i]]
        task[i, 1, r : r + 6, c : c + 6] = 250
    aux = torch.zeros(8, 3, size, size, dtype=torch.uint8)
    aux_perf = torch.tensor([HUMAN] * 4 + [ROBOT] * 4)
    for j in range(4):
        aux[j, 0, 8:14, 4 + 6 * j : 10 + 6 * j] = 180
        aux[4 + j, 2, 8:14, 4 + 6 * j : 10 + 6 * j] = 180
    return task, performer, labels, aux, aux_perf


def _label_from_pixels(img):
    return int(np.argmax([img[1, r : r + 6, c : c + 6].mean() for r, c in SLOTS]))


@pytest.mark.parametrize("mode", ["blend", "composite"])
def test_mixup_shows_both_performers_and_keeps_label(mode):
    task, performer, labels, aux, aux_perf = _task_and_aux()
    mix = TaskPerformerMixup(aux, aux_perf, MixupConfig(mode=mode))
    out = mix(task, performer, generator=torch.Generator().manual_seed(1))
    assert out.shape == task.shape and out.dtype == torch.float32 and 0 <= out.min() and out.max() <= 1
    for i in range(len(task)):
        own = 0 if performer[i] == HUMAN else 2
        other = 2 - own
        assert out[i, own, 24:30, 4:28].min() >= 0.5 * 200 / 255 - 1e-6  # the task performer, dominant
        partner = out[i, other] > 0  # the other performer (only aux frames use this colour here)
        assert partner.sum() == 36 and partner[8:14].sum() == 36  # its whole 6x6 arm block ...
        assert out[i, other][partner].min() >= 0.3 * 180 / 255 - 1e-6  # ... at weight >= 1 - 0.7
        assert out[i, own, 8:14].max() == 0  # mixed with the OTHER performer, never the same one
        assert _label_from_pixels(out[i]) == labels[i]  # the label-deciding pixels survive


def test_mixup_blend_weights_and_reproducible():
    task, performer, _, aux, aux_perf = _task_and_aux()
    mix = TaskPerformerMixup(aux, aux_perf, MixupConfig(task_weight_min=0.6, task_weight_max=0.6))
    a = mix(task, performer, generator=torch.Generator().manual_seed(3))
    b = mix(task, performer, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a, b)
    expected = task.float() / 255 * 0.6
    assert torch.allclose(a[:, :, 24:30], expected[:, :, 24:30], atol=1e-6)  # 0.6 * task where aux is empty


def test_mixup_mode_none_passes_the_task_images_through_without_any_pool():
    task, performer, _, aux, aux_perf = _task_and_aux()
    out = TaskPerformerMixup(aux[:0], aux_perf[:0], MixupConfig(mode="none"))(task, performer)
    assert torch.equal(out, task.float() / 255)


def test_mixup_missing_pool_names_the_performer():
    task, performer, _, aux, aux_perf = _task_and_aux()
    only_humans = TaskPerformerMixup(aux[:4], aux_perf[:4])
    with pytest.raises(ValueError, match="robot aux pool is empty"):
        only_humans(task, performer)
    only_humans(task[performer == ROBOT], performer[performer == ROBOT])  # robots mix with humans: fine
    with pytest.raises(ValueError, match="mixup.mode"):
        MixupConfig(mode="cutmix")


# ---------------------------------------------------------------- SimSiam
def test_simsiam_loss_is_minus_one_for_identical_predictions():
    z = torch.randn(8, 32)
    assert simsiam_loss(z, z, z, z).item() == pytest.approx(-1.0, abs=1e-6)
    assert simsiam_loss(3 * z, z, z, 2 * z).item() == pytest.approx(-1.0, abs=1e-6)  # cosine ignores scale
    assert simsiam_loss(-z, -z, z, z).item() == pytest.approx(1.0, abs=1e-6)


def test_simsiam_stop_gradient():
    torch.manual_seed(0)
    head = SimSiamHead(16, dim=32, pred_dim=8)
    f1, f2 = torch.randn(6, 16, requires_grad=True), torch.randn(6, 16, requires_grad=True)
    p1, p2, z1, z2 = head(f1, f2)
    assert p1.requires_grad and not z1.requires_grad and not z2.requires_grad
    # even undetached targets get no gradient from the loss ...
    za, zb = torch.randn(6, 32, requires_grad=True), torch.randn(6, 32, requires_grad=True)
    simsiam_loss(p1, p2, za, zb).backward()
    assert za.grad is None and zb.grad is None and f1.grad is not None
    # ... and with constant predictions nothing flows back through the target branch at all
    z1_live, z2_live = head.projector(f1), head.projector(f2)
    assert not simsiam_loss(torch.randn(6, 32), torch.randn(6, 32), z1_live, z2_live).requires_grad


def test_ucmr_simsiam_gradients_reach_encoder_only_through_predictor():
    torch.manual_seed(0)
    model = UCMREncoder(TINY_MODEL)
    x1, x2 = torch.rand(4, 3, 32, 32), torch.rand(4, 3, 32, 32)
    simsiam_loss(*model.simsiam_outputs(x1, x2)).backward()
    assert all(p.grad is not None for p in model.simsiam_head.predictor.parameters())
    assert model.backbone.layer1[0].conv1.weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in model.classifier.parameters())


# ---------------------------------------------------------------- augmentations
def test_augment_shapes_flip_and_identity():
    x = torch.rand(5, 3, 24, 24)
    assert torch.allclose(augment_batch(x, AugmentConfig.none(), 24), x, atol=1e-5)
    flip = dataclasses.replace(AugmentConfig.none(), flip_p=1.0)
    assert torch.allclose(augment_batch(x, flip, 24), x.flip(-1), atol=1e-5)
    gray = augment_batch(x, dataclasses.replace(AugmentConfig.none(), grayscale_p=1.0), 24)
    assert torch.allclose(gray[:, 0], gray[:, 1]) and torch.allclose(gray[:, 1], gray[:, 2])
    views = augment_batch(x[:1].expand(4, -1, -1, -1), AugmentConfig(crop_p=1.0), 16, torch.Generator().manual_seed(0))
    assert views.shape == (4, 3, 16, 16) and not torch.allclose(views[0], views[1])  # per-image params


# ---------------------------------------------------------------- encoder interface
def test_make_encoder_interface(caplog):
    u8 = torch.randint(0, 256, (2, 3, 40, 52), dtype=torch.uint8)
    with caplog.at_level(logging.WARNING):
        encoders = {
            "ucmr": make_encoder("ucmr", **dataclasses.asdict(TINY_MODEL)),
            "resnet50": make_encoder("resnet50", image_size=64),
            "simple_cnn": make_encoder("simple_cnn", image_size=64),
        }
    assert "random initialisation" in caplog.text  # resnet50 without local weights says so
    for name, enc in encoders.items():
        enc.eval()
        out_u8, out_f = enc(u8), enc(u8.float() / 255)
        assert out_u8.shape == (2, enc.feature_dim), name
        assert torch.allclose(out_u8, out_f, atol=1e-5), name  # uint8 and [0,1] floats mean the same
        assert isinstance(enc.gradcam_layer(), torch.nn.Module)
    assert encoders["ucmr"].feature_dim == 512
    with pytest.raises(ValueError, match="unknown encoder"):
        make_encoder("vit")
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        encoders["ucmr"](torch.zeros(2, 40, 52, 3))


def test_resnet50_loads_local_weights_only(tmp_path):
    from safetensors.torch import save_file
    from torchvision.models import resnet50

    ref = resnet50(weights=None)
    path = tmp_path / "resnet50.safetensors"
    save_file(ref.state_dict(), str(path))
    enc = make_encoder("resnet50", pretrained_path=str(path), image_size=64)
    assert torch.equal(enc.trunk.layer4[2].conv3.weight, ref.layer4[2].conv3.weight)
    with pytest.raises(FileNotFoundError):
        make_encoder("resnet50", pretrained_path=str(tmp_path / "missing.pth"))


def test_save_load_identical_outputs(tmp_path):
    torch.manual_seed(0)
    model = UCMREncoder(TINY_MODEL)
    model.train()
    model(torch.rand(8, 3, 32, 32))  # move BN running stats away from their init
    model.eval()
    model.save_pretrained(tmp_path / "enc")
    files = sorted(p.name for p in (tmp_path / "enc").iterdir())
    assert "model.safetensors" in files and "config.json" in files
    assert not any(f.endswith((".bin", ".pt", ".pth", ".pkl")) for f in files)
    # fields only, no class name: directories saved before a rename of the class still load
    assert json.loads((tmp_path / "enc/config.json").read_text()) == dataclasses.asdict(model.config)
    loaded = make_encoder("ucmr", path=str(tmp_path / "enc"))
    assert loaded.config == model.config and not loaded.training
    x = torch.randint(0, 256, (3, 3, 48, 48), dtype=torch.uint8)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))
        assert torch.equal(model.logits(x), loaded.logits(x))


# ---------------------------------------------------------------- data validation
def _tiny_set(**overrides) -> EncoderTrainingSet:
    ds = make_synthetic_training_set(
        SyntheticEncoderDataConfig(
            image_size=32, episodes_per_performer=6, frames_per_episode=10, aux_per_performer=20, seed=0
        )
    )
    return dataclasses.replace(ds, **overrides)


def test_bad_inputs_raise_one_clear_error(tmp_path):
    ds = _tiny_set()
    ds.validate()
    cases = {
        "no audio labels": dict(audio_label=None),
        "outside": dict(audio_label=np.full(len(ds), -1)),
        "only one audio class": dict(audio_label=np.zeros(len(ds), dtype=np.int64)),
        "no auxiliary robot images": dict(
            aux_images=ds.aux_images[ds.aux_performer == HUMAN],
            aux_performer=ds.aux_performer[ds.aux_performer == HUMAN],
        ),
        "no auxiliary human images": dict(aux_images=ds.aux_images[:0], aux_performer=ds.aux_performer[:0]),
    }
    for message, change in cases.items():
        with pytest.raises(ValueError, match=message):
            dataclasses.replace(ds, **change).validate()
    cfg = _tiny_cfg(tmp_path / "bad", con=1, crom=1)
    with pytest.raises(ValueError, match="only one audio class"):
        train(cfg, dataclasses.replace(ds, audio_label=np.zeros(len(ds), dtype=np.int64)))
    assert not (tmp_path / "bad").exists()  # failed before any training or checkpoint


def test_split_by_episode_holds_out_whole_episodes():
    ds = _tiny_set()
    tr, he = ds.split_by_episode(0.25, seed=0)
    assert set(tr.episode_index).isdisjoint(he.episode_index)
    assert len(tr) + len(he) == len(ds)
    assert set(he.performer.tolist()) == {HUMAN, ROBOT} == set(tr.performer.tolist())


def test_split_holds_out_a_class_that_only_some_episodes_have():
    """Pour out happens only in failed demos; the held-out split must still contain it."""
    ds = _tiny_set()
    labels = np.where(ds.audio_label == 2, 1, ds.audio_label)  # no pour out anywhere ...
    rare_episode = np.unique(ds.episode_index[ds.performer == HUMAN])[-1]
    labels[(ds.episode_index == rare_episode) & (labels == 1)] = 2  # ... except in one of two human eps
    second = np.unique(ds.episode_index[ds.performer == HUMAN])[0]
    labels[(ds.episode_index == second) & (labels == 1)] = 2
    ds = dataclasses.replace(ds, audio_label=labels)
    for seed in range(8):
        _, held = ds.split_by_episode(0.2, seed=seed)
        assert 2 in held.audio_label[held.performer == HUMAN], seed


def test_cosine_lr_schedule_and_unknown_schedule(tmp_path):
    rates = [stage_lr(2e-4, "cosine", e, 10) for e in range(1, 11)]
    assert rates[0] == pytest.approx(2e-4) and all(a > b > 0 for a, b in zip(rates, rates[1:]))
    assert stage_lr(2e-4, "constant", 7, 10) == 2e-4
    with pytest.raises(ValueError, match="lr_schedule"):
        Trainer(dataclasses.replace(_tiny_cfg(tmp_path / "x", 1, 1), lr_schedule="step"), _tiny_set())


def test_config_presets_parse_and_unknown_keys_fail(tmp_path):
    import draccus

    for scale in ("cpu", "paper"):
        cfg = draccus.parse(EncoderTrainConfig, config_path=REPO / f"recipes/configs/encoder_{scale}.yaml", args=[])
        assert cfg.lr == 2e-4 and cfg.model.feature_dim == 512
    paper = draccus.parse(EncoderTrainConfig, config_path=REPO / "recipes/configs/encoder_paper.yaml", args=[])
    assert (paper.model.backbone, paper.model.image_size) == ("resnet50", 244)
    assert (paper.con.epochs, paper.con.batch_size, paper.crom.epochs, paper.crom.batch_size) == (
        100,
        64,
        400,
        32,
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("con:\n  epoch: 3\n")
    with pytest.raises(Exception, match="epoch"):
        draccus.parse(EncoderTrainConfig, config_path=bad, args=[])
    with pytest.raises(SystemExit):
        draccus.parse(EncoderTrainConfig, args=["--model.backbon=resnet18"])


# ---------------------------------------------------------------- training
def _tiny_cfg(out: Path, con: int, crom: int, **kw) -> EncoderTrainConfig:
    return EncoderTrainConfig(
        model=TINY_MODEL,
        holdout=HoldoutConfig(fraction=0.25),
        con=StageConfig(con, 32),
        crom=StageConfig(crom, 16),
        output_dir=str(out),
        progress=False,
        cpu=True,
        **kw,
    )


def test_tiny_run_learns_proxy_task_above_chance(tmp_path):
    ds = make_synthetic_training_set(
        SyntheticEncoderDataConfig(
            image_size=32, episodes_per_performer=10, frames_per_episode=12, aux_per_performer=30, seed=1
        )
    )
    cfg = dataclasses.replace(_tiny_cfg(tmp_path / "run", con=1, crom=6), lr=1e-3)
    result = train(cfg, ds)
    _, held = ds.split_by_episode(0.25, seed=0)
    chance = np.bincount(held.audio_label).max() / len(held)  # always predicting the majority class
    acc = result.metrics["heldout_acc_mixed"]
    assert acc > chance + 0.1, (acc, chance)
    assert (tmp_path / "run/encoder/model.safetensors").is_file()


def test_resume_after_kill_continues_and_matches_uninterrupted(tmp_path):
    ds = _tiny_set()

    class Killed(Exception):
        pass

    def kill_after_first_epoch(stage, epoch):
        if (stage, epoch) == ("con", 1):
            raise Killed

    cfg = _tiny_cfg(tmp_path / "a", con=2, crom=1)
    with pytest.raises(Killed):
        train(cfg, ds, on_epoch_end=kill_after_first_epoch)
    resumed = train(cfg, ds)
    assert resumed.epochs_run == [("con", 2), ("crom", 1)]  # epoch 1 is not redone
    assert [(h["stage"], h["epoch"]) for h in resumed.history] == [("con", 1), ("con", 2), ("crom", 1)]
    straight = train(dataclasses.replace(cfg, output_dir=str(tmp_path / "b")), ds)
    for (k, a), b in zip(resumed.model.state_dict().items(), straight.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    again = train(cfg, ds)  # a finished run has nothing left to do
    assert again.epochs_run == []
    with pytest.raises(ValueError, match="resume"):
        train(dataclasses.replace(cfg, resume=False), ds)
    other = dataclasses.replace(ds, audio_label=np.roll(ds.audio_label, 1))
    with pytest.raises(ValueError, match="training data"):
        train(cfg, other)
    with pytest.raises(ValueError, match="`holdout` config"):
        train(dataclasses.replace(cfg, holdout=HoldoutConfig(fraction=0.5)), ds)


# ---------------------------------------------------------------- layering
def test_the_interface_imports_no_encoder():
    """base.py is what every encoder imports, so it imports none of them (the factory sits above both);
    tests/test_architecture.py checks the package-wide layers and cycles."""
    tree = ast.parse((REPO / "ucmr_policy/encoders/base.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert imported and not {m for m in imported if m.startswith("ucmr_policy.encoders")}, imported


def test_the_encoder_fingerprint_follows_the_saved_tensors_not_their_order(tmp_path):
    """The build a reward landscape report records (`encoder_fingerprint`)."""
    import torch
    from safetensors.torch import save_file

    from ucmr_policy.encoders.checkpoint import saved_weights_fingerprint

    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d in (a, b, c):
        d.mkdir()
    w, bias = torch.arange(6.0).reshape(2, 3), torch.ones(2)
    save_file({"w": w, "b": bias}, a / "model.safetensors")
    save_file({"b": bias, "w": w}, b / "model.safetensors")
    save_file({"w": w, "b": bias + 1e-6}, c / "model.safetensors")
    assert saved_weights_fingerprint(a) == saved_weights_fingerprint(b)
    assert saved_weights_fingerprint(a) != saved_weights_fingerprint(c)
    assert saved_weights_fingerprint(tmp_path / "none") is None
