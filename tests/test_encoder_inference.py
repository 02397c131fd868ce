"""A frozen encoder's fast path (`ImageEncoder._inference_encode`): BatchNorm folded, channels-last.

The policy loop and the reward encode every frame with a frozen encoder; the folded copy must give
the encoder's own features and follow its weights whenever they change."""

from __future__ import annotations

import pytest
import torch

from ucmr_policy.encoders.baselines import SimpleCNNEncoder
from ucmr_policy.encoders.ucmr import UCMREncoder, UCMREncoderConfig


def small_ucmr(seed: int) -> UCMREncoder:
    torch.manual_seed(seed)
    return UCMREncoder(UCMREncoderConfig(backbone="resnet_small", image_size=64, proj_dim=64, pred_dim=32)).eval()


def trained_stats(encoder: UCMREncoder, seed: int) -> UCMREncoder:
    """Non-trivial BatchNorm statistics (a fresh BN is the identity, and folding it would change nothing)."""
    torch.manual_seed(seed)
    encoder.train()
    with torch.no_grad():
        for _ in range(3):
            encoder(torch.rand(16, 3, 64, 64) * 2.0)
    return encoder.eval()


FRAMES = torch.randint(0, 256, (6, 3, 64, 64), dtype=torch.uint8)


def plain(encoder) -> torch.Tensor:
    return encoder.encode(encoder.preprocess(FRAMES))


@pytest.mark.parametrize("make", [lambda: trained_stats(small_ucmr(0), 1), lambda: SimpleCNNEncoder().eval()])
def test_frozen_features_are_the_encoder_s_own_and_come_from_the_folded_copy(make):
    encoder = make()
    with torch.no_grad():
        fast = encoder(FRAMES)
        reference = plain(encoder)
    assert encoder.__dict__["_inference_cache"][1] is not None  # the folded copy ran
    torch.testing.assert_close(fast, reference, rtol=1e-4, atol=1e-5)


def test_the_folded_copy_follows_the_weights_when_they_are_loaded_or_trained():
    encoder, other = trained_stats(small_ucmr(0), 1), trained_stats(small_ucmr(2), 3)
    with torch.no_grad():
        before = encoder(FRAMES)
        encoder.load_state_dict(other.state_dict())
        loaded = encoder(FRAMES)
    assert not torch.allclose(before, loaded, atol=1e-3)
    torch.testing.assert_close(loaded, plain(other).detach(), rtol=1e-4, atol=1e-5)
    optimizer = torch.optim.SGD(encoder.parameters(), lr=0.5)
    encoder.train()
    encoder(FRAMES).square().mean().backward()
    optimizer.step()
    encoder.eval()
    with torch.no_grad():
        torch.testing.assert_close(encoder(FRAMES), plain(encoder), rtol=1e-4, atol=1e-5)


def test_training_mode_and_gradients_take_the_encoder_s_own_path():
    encoder = trained_stats(small_ucmr(0), 1).train()
    with torch.no_grad():
        batch_stats = encoder(FRAMES)  # BatchNorm on this batch's statistics, not the running ones
    assert "_inference_cache" not in encoder.__dict__
    encoder.eval()
    features = encoder(FRAMES)
    assert features.requires_grad and "_inference_cache" not in encoder.__dict__
    assert not torch.allclose(batch_stats, features.detach(), atol=1e-3)
