"""Models by name plus kwargs, and the paper's variants (Table 1 and the ablations of Figure 8).

    model = build_model("neonav", backbone="resnest50", generator="pixel")
    model, loss_kwargs = build_variant("improved")
    loss_fn = neonav_jax.losses.make_loss_fn(model, **loss_kwargs)
    variables = init_variables(model, key, image_size=64)

A backbone is named (resolved by `backbones.get_backbone(name, **backbone_kwargs)`, e.g.
``backbone_kwargs=dict(width=8, stage_sizes=(1, 1, 1, 1))`` for a tiny one, or ``dtype``) or
passed as a Flax module following the backbone contract of docs/interfaces.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

from neonav_jax.models.backbones import get_backbone
from neonav_jax.models.neonav import NUM_ACTIONS, NeoNav, PlainNav

__all__ = [
    "MODELS",
    "VARIANTS",
    "NeoNav",
    "PlainNav",
    "Variant",
    "build_model",
    "build_variant",
    "dummy_batch",
    "init_variables",
]

MODELS: dict[str, type[nn.Module]] = {"neonav": NeoNav, "plain": PlainNav}


@dataclasses.dataclass(frozen=True)
class Variant:
    """One row of the paper's comparisons: a model, a backbone and a latent divergence.

    ``divergence`` is the `make_loss_fn` option: ``"kl"`` (equation 4), ``"sinkhorn"``
    (equation 11) or ``"none"`` (no generative part: J = gamma * CE).
    """

    model: Literal["neonav", "plain"]
    backbone: str
    divergence: Literal["kl", "sinkhorn", "none"]
    description: str

    def loss_kwargs(self) -> dict[str, Any]:
        return {"divergence": self.divergence}


VARIANTS: dict[str, Variant] = {
    "neonav": Variant("neonav", "resnet50", "kl", "NeoNav: ResNet-50 + KL (equation 4)"),
    "neonav_resnest": Variant("neonav", "resnest50", "kl", "NeoNav with ResNeSt-50 + KL"),
    "neonav_csp": Variant("neonav", "csp_resnest50", "kl", "NeoNav with CSP-ResNeSt-50 + KL"),
    "neonav_resnest_sinkhorn": Variant(
        "neonav", "resnest50", "sinkhorn", "NeoNav with ResNeSt-50 + Sinkhorn (equation 11)"
    ),
    "neonav_sinkhorn": Variant(
        "neonav", "resnet50", "sinkhorn", "NeoNav: ResNet-50 + Sinkhorn (equation 11)"
    ),
    "improved": Variant(
        "neonav", "csp_resnest50", "sinkhorn", "the improved model: CSP-ResNeSt-50 + Sinkhorn"
    ),
    "ablation_a": Variant(
        "plain", "resnet50", "none", "Fig. 8 A: plain navigation network, no generative part"
    ),
    "ablation_b": Variant("neonav", "resnet50", "kl", "Fig. 8 B: NeoNav (ResNet-50 + KL)"),
    "ablation_c": Variant(
        "neonav", "resnest50", "kl", "Fig. 8 C: NeoNav + split attention (ResNeSt-50 + KL)"
    ),
    "ablation_d": Variant(
        "neonav",
        "csp_resnest50",
        "sinkhorn",
        "Fig. 8 D: the full model (CSP-ResNeSt-50 + Sinkhorn)",
    ),
}


def _resolve_backbone(
    backbone: str | nn.Module | None, backbone_kwargs: Mapping[str, Any] | None
) -> nn.Module | None:
    if backbone is None:  # the model takes precomputed features (a frozen encoder's table)
        return None
    if isinstance(backbone, nn.Module):
        if backbone_kwargs:
            raise ValueError("backbone_kwargs only apply to a backbone given by name")
        return backbone
    if not isinstance(backbone, str):
        raise TypeError(f"backbone must be a name or a flax Module, got {type(backbone)!r}")
    return get_backbone(backbone, **dict(backbone_kwargs or {}))


def build_model(
    name: str = "neonav",
    *,
    backbone: str | nn.Module = "resnet50",
    backbone_kwargs: Mapping[str, Any] | None = None,
    **kwargs: Any,
) -> nn.Module:
    """A model by name (``"neonav"`` -> `NeoNav`, ``"plain"`` -> `PlainNav`).

    ``kwargs`` are the model's attributes (generator, latent_dim, hidden_dim, classifier_dims,
    deconv_channels, dtype, ...; see the class docstrings).
    """
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")
    return MODELS[name](backbone=_resolve_backbone(backbone, backbone_kwargs), **kwargs)


def build_variant(
    name: str,
    *,
    backbone: nn.Module | None = None,
    backbone_kwargs: Mapping[str, Any] | None = None,
    features: bool = False,
    **kwargs: Any,
) -> tuple[nn.Module, dict[str, Any]]:
    """``(model, loss_kwargs)`` of a named variant; ``loss_kwargs`` go to `make_loss_fn`.

    ``features=True``: the variant's heads without a backbone, over precomputed features
    (the frozen-encoder path; the encoder is built apart, `tables/encoder.py`).
    ``backbone`` (a module) overrides the variant's named backbone (tests); ``kwargs`` go to
    the model (a `PlainNav` ignores the generative options: generator, latent_dim,
    deconv_channels, min_sigma).
    """
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; choose one of {sorted(VARIANTS)}")
    v = VARIANTS[name]
    if v.model == "plain":
        for k in ("generator", "latent_dim", "deconv_channels", "min_sigma", "classifier_goal"):
            kwargs.pop(k, None)
    if features:
        return MODELS[v.model](backbone=None, **kwargs), v.loss_kwargs()
    model = build_model(
        v.model,
        backbone=backbone if backbone is not None else v.backbone,
        backbone_kwargs=None if backbone is not None else backbone_kwargs,
        **kwargs,
    )
    return model, v.loss_kwargs()


def dummy_batch(
    batch_size: int = 2, image_size: int = 64, feature_dim: int | None = None
) -> dict[str, jax.Array]:
    """A zero training batch of the contract's shapes and dtypes (for init and tracing):
    images ``[B, S, S, 3] uint8``, or with `feature_dim` features ``[B, D] float32``."""
    if feature_dim is not None:
        img = jnp.zeros((batch_size, feature_dim), jnp.float32)
    else:
        img = jnp.zeros((batch_size, image_size, image_size, 3), jnp.uint8)
    act = jnp.zeros((batch_size,), jnp.int32)
    return dict(
        obs=img,
        goal=img,
        next_obs=img,
        prev_action=act - 1,
        action=act,
        labels=jnp.zeros((batch_size, NUM_ACTIONS), bool),
    )


def init_variables(
    model: nn.Module,
    key: jax.Array,
    image_size: int = 64,
    batch_size: int = 2,
    feature_dim: int | None = None,
) -> dict[str, Any]:
    """``{"params": ..., "batch_stats": ...}`` (batch_stats only if the backbone has any);
    `feature_dim` for a model on precomputed features (``backbone=None``).

    Jitted: run eagerly, init dispatches every initializer and layer as its own tiny program
    (hundreds of compilations, each too small for the persistent cache), which cost every
    process many seconds; one program is compiled once and cached."""

    @jax.jit
    def init(key):
        b = dummy_batch(batch_size, image_size, feature_dim)
        kp, kl = jax.random.split(key)
        return model.init(
            {"params": kp, "latent": kl},
            b["obs"],
            b["goal"],
            b["prev_action"],
            b["action"],
            b["next_obs"],
            train=False,
        )

    return dict(init(key))
