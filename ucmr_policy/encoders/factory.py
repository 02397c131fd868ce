"""Encoders by name: `make_encoder("ucmr" | "resnet50" | "simple_cnn", **kwargs)`.

The built-in encoders are registered here, below their modules (which only know the interface in
`base.py`), so the registry has no import cycle. A new encoder registers itself with
`register_encoder(name)(factory)`; a factory takes keyword arguments and returns an `ImageEncoder`.
The second paper's encoders ("ec2", "r3m", "bcz") do so in `ucmr_policy.fewshot`, which sits above
this package, so they exist once their module is imported.
"""

from __future__ import annotations

from collections.abc import Callable

from ucmr_policy.encoders.base import ImageEncoder
from ucmr_policy.encoders.baselines import ResNet50Encoder, SimpleCNNEncoder
from ucmr_policy.encoders.ucmr import make_ucmr_encoder

EncoderFactory = Callable[..., ImageEncoder]

_REGISTRY: dict[str, EncoderFactory] = {}


def register_encoder(name: str) -> Callable[[EncoderFactory], EncoderFactory]:
    """Decorator that makes a factory (or class) available as `make_encoder(name, ...)`."""

    def wrap(factory: EncoderFactory) -> EncoderFactory:
        if name in _REGISTRY:
            raise ValueError(f"encoder {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return wrap


def available_encoders() -> list[str]:
    return sorted(_REGISTRY)


def make_encoder(name: str, **kwargs) -> ImageEncoder:
    """Build a registered encoder (see each factory for its kwargs; "ucmr" takes `path=` or config fields)."""
    if name not in _REGISTRY:
        raise ValueError(
            f"unknown encoder {name!r}; available: {available_encoders()} "
            "(ec2, r3m, bcz register when `ucmr_policy.fewshot.<name>` is imported)"
        )
    return _REGISTRY[name](**kwargs)


register_encoder("ucmr")(make_ucmr_encoder)
register_encoder("resnet50")(ResNet50Encoder)
register_encoder("simple_cnn")(SimpleCNNEncoder)
