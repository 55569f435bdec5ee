"""Import timm ``resnet50`` / ``resnest50d`` weights into the Flax backbones.

    import timm, torch
    model = timm.create_model("resnest50d", pretrained=False)   # or pretrained=True
    module = get_backbone("resnest50", num_classes=1000)
    variables = load_timm_state_dict(module, model.state_dict())
    logits, fmap = module.apply(variables, x_nhwc, train=False)

Key mapping (torch key -> Flax path in ``params`` / ``batch_stats``); a numeric index of a
``nn.Sequential`` joins its parent:

==========================================  ==============================================
timm key                                    Flax path
==========================================  ==============================================
``conv1.weight``, ``bn1.*``  (7x7 stem)     ``stem_conv``, ``stem_bn``
``conv1.{0,3,6}.weight`` (deep stem)        ``stem_conv{1,2,3}``
``conv1.{1,4}.*``, ``bn1.*`` (deep stem)    ``stem_bn{1,2}``, ``stem_bn3``
``layer{s}.{b}.<name>``                     ``layer{s}_{b}/<name>`` (conv1, bn1, ..., bn3)
``layer{s}.{b}.conv2.{conv,bn0,fc1,bn1,fc2}``  ``layer{s}_{b}/conv2/<same>`` (split attention)
``layer{s}.{b}.downsample.{i}`` (conv / BN)  ``layer{s}_{b}/downsample_conv`` / ``_bn``
                                            (resnet50: i = 0, 1; resnest50d: i = 1, 2, the
                                            average pool at index 0 has no weights)
``fc.weight``, ``fc.bias``                  ``head/kernel`` (transposed), ``head/bias``
==========================================  ==============================================

Leaves: conv ``weight [O, I/g, kh, kw]`` -> ``kernel [kh, kw, I/g, O]`` (OIHW -> HWIO; the
group blocks keep their order), conv/linear ``bias`` -> ``bias``, linear ``weight [O, I]`` ->
``kernel [I, O]``; BatchNorm ``weight`` -> ``scale``, ``bias`` -> ``bias`` (params),
``running_mean`` -> ``mean``, ``running_var`` -> ``var`` (batch_stats), ``num_batches_tracked``
dropped. BatchNorm eps is torch's 1e-5 on both sides. Every Flax leaf must be filled and every
timm tensor used, with matching shapes, or a ``ValueError`` names the offending keys (CBAM and
CSP-ResNeSt have no timm counterpart).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import traverse_util

__all__ = ["load_timm_state_dict", "timm_key_to_flax"]

_BN_LEAVES = {
    "weight": ("params", "scale"),
    "bias": ("params", "bias"),
    "running_mean": ("batch_stats", "mean"),
    "running_var": ("batch_stats", "var"),
}
_DEEP_STEM = {"conv1.0": "stem_conv1", "conv1.1": "stem_bn1", "conv1.3": "stem_conv2",
              "conv1.4": "stem_bn2", "conv1.6": "stem_conv3", "bn1": "stem_bn3"}  # fmt: skip
_STEM = {"conv1": "stem_conv", "bn1": "stem_bn"}


def _to_numpy(v: Any) -> np.ndarray:
    if hasattr(v, "detach"):  # a torch tensor; torch itself is not imported here
        v = v.detach().cpu().float().numpy()
    return np.asarray(v, dtype=np.float32)


def _module_path(prefix: str, state_dict: Mapping[str, Any], deep_stem: bool) -> tuple[str, ...]:
    """timm module name (``layer2.0.downsample.1``) -> Flax module path."""
    stem = _DEEP_STEM if deep_stem else _STEM
    if prefix in stem:
        return (stem[prefix],)
    if prefix == "fc":
        return ("head",)
    m = re.fullmatch(r"layer(\d+)\.(\d+)\.(.+)", prefix)
    if m is None:
        raise ValueError(f"timm module {prefix!r} has no Flax counterpart")
    block, rest = f"layer{m[1]}_{m[2]}", m[3]
    if re.fullmatch(r"downsample\.\d+", rest):
        is_conv = np.ndim(state_dict[f"{prefix}.weight"]) == 4
        return (block, "downsample_conv" if is_conv else "downsample_bn")
    return (block, *rest.split("."))


def timm_key_to_flax(
    key: str, state_dict: Mapping[str, Any]
) -> tuple[str, tuple[str, ...], np.ndarray] | None:
    """One timm tensor -> ``(collection, flax path, array in Flax layout)``; None if dropped.

    ``state_dict`` is needed to tell BN from conv modules and deep from 7x7 stems.
    """
    prefix, leaf = key.rsplit(".", 1)
    if leaf == "num_batches_tracked":
        return None
    deep_stem = "conv1.0.weight" in state_dict
    path = _module_path(prefix, state_dict, deep_stem)
    value = _to_numpy(state_dict[key])
    if f"{prefix}.running_mean" in state_dict:  # BatchNorm
        collection, name = _BN_LEAVES[leaf]
        return collection, (*path, name), value
    if leaf == "bias":
        return "params", (*path, "bias"), value
    if leaf != "weight":
        raise ValueError(f"unexpected timm tensor {key!r}")
    if value.ndim == 4:  # conv OIHW -> HWIO
        return "params", (*path, "kernel"), value.transpose(2, 3, 1, 0)
    if value.ndim == 2:  # linear [out, in] -> [in, out]
        return "params", (*path, "kernel"), value.T
    raise ValueError(f"timm tensor {key!r} has unexpected shape {value.shape}")


def load_timm_state_dict(
    module: nn.Module, state_dict: Mapping[str, Any], *, image_size: int = 64
) -> dict[str, Any]:
    """Map a timm ``resnet50`` / ``resnest50d`` state_dict onto ``module``'s variables.

    Args:
        module: a backbone from ``get_backbone`` whose structure matches the timm model
            (``num_classes=1000`` for a timm model with its head; tiny widths work when the
            timm model was built with the same ``channels`` / ``stem_width``).
        state_dict: ``model.state_dict()`` (torch tensors or numpy arrays).
        image_size: input size used to trace the variable shapes (no compute).

    Returns:
        ``{"params": ..., "batch_stats": ...}`` of float32 ``jax.Array`` for ``module.apply``.

    Raises:
        ValueError: naming the Flax leaves left unfilled, the timm keys with no Flax
            counterpart, or a shape mismatch.
    """
    x = jax.ShapeDtypeStruct((1, image_size, image_size, 3), jnp.float32)
    template = jax.eval_shape(lambda x: module.init(jax.random.key(0), x, train=False), x)
    flat = {
        (col, *path): leaf
        for col in ("params", "batch_stats")
        for path, leaf in traverse_util.flatten_dict(template.get(col, {})).items()
    }
    out: dict[tuple[str, ...], jax.Array] = {}
    unknown = []
    for key in state_dict:
        try:
            mapped = timm_key_to_flax(key, state_dict)
        except ValueError:
            unknown.append(key)
            continue
        if mapped is None:
            continue
        col, path, value = mapped
        target = flat.get((col, *path))
        if target is None:
            unknown.append(key)
            continue
        if tuple(target.shape) != value.shape:
            raise ValueError(
                f"timm {key!r} {value.shape} does not fit Flax {'/'.join((col, *path))} "
                f"{tuple(target.shape)}: build the Flax module with the timm model's widths"
            )
        out[(col, *path)] = jnp.asarray(value)
    missing = sorted("/".join(k) for k in flat if k not in out)
    if unknown or missing:
        raise ValueError(
            f"timm state_dict does not match the module: no Flax leaf for {unknown[:8]}"
            f"{' ...' if len(unknown) > 8 else ''}; unfilled Flax leaves {missing[:8]}"
            f"{' ...' if len(missing) > 8 else ''}"
        )
    result: dict[str, Any] = {}
    for (col, *path), v in out.items():
        result.setdefault(col, {})[tuple(path)] = v
    return {col: traverse_util.unflatten_dict(tree) for col, tree in result.items()}
