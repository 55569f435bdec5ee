"""Flax backbones against timm, without torch: imported weights give timm's outputs.

timm's outputs for seeded numpy weights are stored in ``tests/data/golden/timm.npz``
(`timm_cases`; tests/models/test_backbone_timm.py holds that file to timm where torch is
installed, and writes it). Here the same numpy weights go through `load_timm_state_dict` into
the Flax backbone, eval mode, float32, and the outputs must match: ``max |flax - timm| /
max |timm| < 1e-4`` for the feature map and the logits, at 64x64 and at odd map sizes.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
import pytest
import timm_cases as tc

from neonav_jax.models.backbones import get_backbone
from neonav_jax.models.backbones.common import avg_pool_ceil, avg_pool_torch
from neonav_jax.models.backbones.timm_import import load_timm_state_dict

RTOL = 1e-4  # max |flax - timm| / max |timm|
jit = functools.partial(
    jax.jit,
    compiler_options={
        "xla_backend_optimization_level": 0,
        "xla_llvm_disable_expensive_passes": True,
    },
)


@pytest.fixture(scope="module")
def golden():
    return tc.load_golden()


def errors(case: str, golden: dict) -> dict[int, tuple[float, float]]:
    """Relative errors of (feature map, logits) per input size; checks the parameter count."""
    name, kwargs = tc.CASES[case]["flax"]
    module = get_backbone(name, **kwargs)
    manifest = golden["manifest"][case]
    variables = load_timm_state_dict(module, tc.state_dict(manifest))
    n_params = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(variables["params"]))
    assert n_params == sum(int(np.prod(s)) for _, s, is_param in manifest if is_param)
    apply = jit(functools.partial(module.apply, train=False))
    out = {}
    for size in tc.CASES[case]["sizes"]:
        logits, fmap = apply(variables, tc.inputs(size))
        want_fmap = golden["out"][f"{case}/{size}/fmap"]
        assert fmap.shape == want_fmap.shape
        out[size] = (
            tc.relative_error(fmap, want_fmap),
            tc.relative_error(logits, golden["out"][f"{case}/{size}/logits"]),
        )
    return out


@pytest.mark.parametrize("case", ["tiny_resnet50", "tiny_resnest50"])
def test_tiny_parity(golden, case):
    """Same code paths as the full models at 1/8 width: 64x64 and two odd sizes."""
    errs = errors(case, golden)
    print(f"{case} vs timm {golden['versions']}: relative errors (feature map, logits) {errs}")
    assert all(e < RTOL for pair in errs.values() for e in pair), errs


@pytest.mark.slow
@pytest.mark.parametrize("case", ["resnet50", "resnest50d"])
def test_full_size_parity(golden, case):
    """timm's full model with its 1000-class head: parameter count and outputs at 64 and 80."""
    errs = errors(case, golden)
    print(f"{case} vs timm {golden['versions']}: relative errors (feature map, logits) {errs}")
    assert all(e < RTOL for pair in errs.values() for e in pair), errs


def test_a_wrong_weight_is_caught(golden):
    """The comparison can fail: one BN scale off by 10 % moves the outputs past RTOL."""
    case = "tiny_resnest50"
    name, kwargs = tc.CASES[case]["flax"]
    module = get_backbone(name, **kwargs)
    sd = tc.state_dict(golden["manifest"][case])
    sd["layer2.0.bn1.weight"] = sd["layer2.0.bn1.weight"] * 1.1
    logits, _ = jit(functools.partial(module.apply, train=False))(
        load_timm_state_dict(module, sd), tc.inputs(64)
    )
    assert tc.relative_error(logits, golden["out"][f"{case}/64/logits"]) > RTOL


def test_import_rejects_mismatched_models(golden):
    sd = tc.state_dict(golden["manifest"]["one_block_resnet50"])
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


@pytest.mark.parametrize("size", tc.POOL_SIZES)
def test_pooling_matches_torch(golden, size):
    """Ceil-mode avg-down pool (count_include_pad=False) and avd pool (count_include_pad=True)."""
    x = tc.pool_input(size)
    np.testing.assert_allclose(avg_pool_ceil(x), golden["out"][f"pool/{size}/down"], atol=1e-6)
    np.testing.assert_allclose(avg_pool_torch(x), golden["out"][f"pool/{size}/avd"], atol=1e-6)


def test_a_missing_golden_says_how_to_write_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="test_backbone_timm.py"):
        tc.load_golden(tmp_path / "timm.npz")


def test_state_dict_is_seeded_and_shaped(golden):
    manifest = golden["manifest"]["tiny_resnet50"]
    a, b = tc.state_dict(manifest), tc.state_dict(manifest)
    assert list(a) == [k for k, _, _ in manifest]
    assert all(np.array_equal(a[k], b[k]) and a[k].shape == tuple(s) for k, s, _ in manifest)
    assert not np.array_equal(a["conv1.weight"], tc.state_dict(manifest, seed=1)["conv1.weight"])
