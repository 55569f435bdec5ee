"""Flax backbones against timm: imported weights give timm's outputs (eval mode, float32).

Nothing is downloaded: timm models are built with ``pretrained=False`` and random weights,
BatchNorm affine parameters and running statistics are randomised before the import (fresh
statistics would make every BN nearly the identity), and the comparison runs at 64x64 and at
sizes whose feature maps are odd (80: 20 -> 10 -> 5 -> 3; 45: 12 -> 6 -> 3 -> 2), where the
ceil-mode avg-down shortcut and the avd pooling must agree in size and value.
"""

from __future__ import annotations

import functools
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

torch = pytest.importorskip("torch")
timm = pytest.importorskip("timm")

from timm.models.resnest import ResNestBottleneck  # noqa: E402
from timm.models.resnet import Bottleneck, ResNet  # noqa: E402

from neonav_jax.models.backbones import get_backbone  # noqa: E402
from neonav_jax.models.backbones.common import avg_pool_ceil, avg_pool_torch  # noqa: E402
from neonav_jax.models.backbones.timm_import import load_timm_state_dict  # noqa: E402

RTOL = 1e-4  # max |flax - timm| / max |timm|
jit = functools.partial(
    jax.jit,
    compiler_options={
        "xla_backend_optimization_level": 0,
        "xla_llvm_disable_expensive_passes": True,
    },
)


def randomize_bn(model: torch.nn.Module, seed: int = 1) -> torch.nn.Module:
    """Random BN scale, shift and running statistics; eval mode."""
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.weight.data = torch.rand(m.weight.shape, generator=g) + 0.5
            m.bias.data = torch.randn(m.bias.shape, generator=g) * 0.1
            m.running_mean.data = torch.randn(m.running_mean.shape, generator=g) * 0.1
            m.running_var.data = torch.rand(m.running_var.shape, generator=g) + 0.5
    return model.eval()


def relative_error(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.abs(a - b).max() / np.abs(b).max())


def compare(module, model, sizes, batch=2) -> dict[int, tuple[float, float]]:
    """Relative errors of (feature map, logits) per input size."""
    variables = load_timm_state_dict(module, model.state_dict())
    apply = jit(functools.partial(module.apply, train=False))
    errors = {}
    for size in sizes:
        x = np.random.default_rng(size).uniform(size=(batch, size, size, 3)).astype(np.float32)
        with torch.no_grad():
            fmap_t = model.forward_features(torch.from_numpy(x.transpose(0, 3, 1, 2)))
            logits_t = model.forward_head(fmap_t).numpy()
        logits, fmap = apply(variables, x)
        assert fmap.shape == tuple(fmap_t.permute(0, 2, 3, 1).shape)
        errors[size] = (
            relative_error(fmap, fmap_t.permute(0, 2, 3, 1).numpy()),
            relative_error(logits, logits_t),
        )
    return errors


def n_params(tree) -> int:
    return sum(int(np.prod(x.shape)) for x in jax.tree.leaves(tree))


TINY_CASES = {
    "resnet50": (
        lambda: ResNet(
            block=Bottleneck, layers=[2, 1, 1, 1], channels=(8, 16, 32, 64), num_classes=10
        ),
        dict(width=8, stage_sizes=(2, 1, 1, 1), stem_width=64, num_classes=10),
    ),
    "resnest50": (
        lambda: ResNet(
            block=ResNestBottleneck,
            layers=[2, 1, 1, 1],
            stem_type="deep",
            stem_width=8,
            avg_down=True,
            channels=(8, 16, 32, 64),
            block_args=dict(radix=2, avd=True, avd_first=False),
            num_classes=10,
        ),
        dict(width=8, stage_sizes=(2, 1, 1, 1), stem_width=8, num_classes=10),
    ),
}


@pytest.mark.parametrize("name", sorted(TINY_CASES))
def test_tiny_parity(name):
    """Same code paths as the full models at 1/8 width: 64x64 and two odd sizes."""
    torch.manual_seed(0)
    make_timm, kwargs = TINY_CASES[name]
    model = randomize_bn(make_timm())
    module = get_backbone(name, **kwargs)
    errors = compare(module, model, sizes=(64, 80, 45))
    print(f"tiny {name} vs timm: relative errors (feature map, logits) {errors}")
    assert all(e < RTOL for pair in errors.values() for e in pair), errors


@pytest.mark.slow
@pytest.mark.parametrize("name, timm_name", [("resnet50", "resnet50"), ("resnest50", "resnest50d")])
def test_full_size_parity(name, timm_name):
    """timm's full model with its 1000-class head: parameter count and outputs at 64 and 80."""
    torch.manual_seed(0)
    model = randomize_bn(timm.create_model(timm_name, pretrained=False))
    module = get_backbone(name, num_classes=1000)
    variables = jax.eval_shape(
        lambda: module.init(jax.random.key(0), jnp.zeros((1, 64, 64, 3)), train=False)
    )
    assert n_params(variables["params"]) == sum(p.numel() for p in model.parameters())
    errors = compare(module, model, sizes=(64, 80))
    print(f"{name} vs timm {timm_name}: relative errors (feature map, logits) {errors}")
    assert all(e < RTOL for pair in errors.values() for e in pair), errors


def test_import_rejects_mismatched_models():
    model = ResNet(block=Bottleneck, layers=[1, 1, 1, 1], channels=(8, 16, 32, 64))
    sd = model.state_dict()
    wider = get_backbone("resnet50", width=16, stage_sizes=(1, 1, 1, 1), num_classes=1000)
    with pytest.raises(ValueError, match="does not fit"):
        load_timm_state_dict(wider, sd)
    same = get_backbone(
        "resnet50", width=8, stage_sizes=(1, 1, 1, 1), stem_width=64, num_classes=1000
    )
    load_timm_state_dict(same, sd)  # fits
    with pytest.raises(ValueError, match="unfilled.*layer1_0/conv1"):
        load_timm_state_dict(same, {k: v for k, v in sd.items() if k != "layer1.0.conv1.weight"})
    deeper = get_backbone(
        "resnet50", width=8, stage_sizes=(2, 1, 1, 1), stem_width=64, num_classes=1000
    )
    with pytest.raises(ValueError, match="layer1_1"):
        load_timm_state_dict(deeper, sd)


@pytest.mark.parametrize("size", [4, 5, 6, 7, 9])
def test_pooling_matches_torch(size):
    """Ceil-mode avg-down pool (count_include_pad=False) and avd pool (count_include_pad=True)."""
    x = np.random.default_rng(size).normal(size=(2, size, size + 2, 3)).astype(np.float32)
    xt = torch.from_numpy(x.transpose(0, 3, 1, 2))
    down = torch.nn.AvgPool2d(2, 2, ceil_mode=True, count_include_pad=False)(xt)
    avd = torch.nn.AvgPool2d(3, 2, padding=1)(xt)
    np.testing.assert_allclose(avg_pool_ceil(x), down.numpy().transpose(0, 2, 3, 1), atol=1e-6)
    np.testing.assert_allclose(avg_pool_torch(x), avd.numpy().transpose(0, 2, 3, 1), atol=1e-6)
