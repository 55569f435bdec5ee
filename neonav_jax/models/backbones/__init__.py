"""Backbones by name: ResNet-50, ResNeSt-50, CSP-ResNeSt-50 (each with optional CBAM).

    module = get_backbone("resnest50", width=8, stage_sizes=(1, 1, 1, 1))  # tiny, for tests
    variables = module.init(key, x, train=False)
    (features, fmap), updates = module.apply(variables, x, train=True, mutable=["batch_stats"])
    features, fmap = module.apply(variables, x, train=False)

``x [B, H, W, 3] float32`` -> ``features [B, D] float32`` (global average pool) and
``feature_map [B, h, w, D] float32`` (the last stage, ``h = W/32`` rounded up at each stride),
``D = module.num_features`` (2048 at full size). With ``num_classes`` set (1000 for parity with
timm), the first output is the head's ``logits [B, num_classes]`` instead of the features.
``timm_import.load_timm_state_dict`` imports timm ``resnet50`` / ``resnest50d`` weights.
"""

from __future__ import annotations

from collections.abc import Callable

import flax.linen as nn

from neonav_jax.models.backbones.cbam import CBAM
from neonav_jax.models.backbones.csp import CSPResNeSt
from neonav_jax.models.backbones.resnest import ResNeSt
from neonav_jax.models.backbones.resnet import ResNet

__all__ = ["BACKBONES", "CBAM", "CSPResNeSt", "ResNeSt", "ResNet", "get_backbone", "num_features"]

BACKBONES: dict[str, Callable[..., nn.Module]] = {
    "resnet50": ResNet,
    "resnest50": ResNeSt,
    "csp_resnest50": CSPResNeSt,
}


def get_backbone(name: str, **kwargs) -> nn.Module:
    """A backbone module by name.

    Args:
        name: "resnet50", "resnest50" or "csp_resnest50".
        **kwargs: module attributes: ``width`` (stage-1 planes, 64), ``stage_sizes``
            ((3, 4, 6, 3)), ``stem_width``, ``cbam`` (False), ``num_classes`` (None: no head),
            ``dtype`` (jnp.float32 or jnp.bfloat16 compute; params and statistics stay
            float32), ``radix`` (ResNeSt/CSP, 2), ``zero_init_last`` (True, as timm).
    """
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r}; choose one of {sorted(BACKBONES)}")
    try:
        return BACKBONES[name](**kwargs)
    except TypeError as e:
        raise TypeError(f"backbone {name!r}: {e}") from e


def num_features(name: str, **kwargs) -> int:
    """Width ``D`` of the features of ``get_backbone(name, **kwargs)`` (2048 at full size)."""
    return get_backbone(name, **kwargs).num_features
