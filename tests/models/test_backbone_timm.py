"""The timm golden file against timm itself (torch and timm installed; skipped without them).

tests/models/test_backbone_golden.py holds the Flax backbones to ``tests/data/golden/timm.npz``
without torch; this module holds that file to timm: the same keys and shapes, and timm's
outputs for the same numpy weights (`timm_cases`). Run as a script, it writes the file:

    pip install -e '.[torch]' && python tests/models/test_backbone_timm.py

Nothing is downloaded: timm models are built with ``pretrained=False``; eval mode, float32.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # timm_cases, when run as a script
import timm_cases as tc  # noqa: E402

torch = pytest.importorskip("torch")
timm = pytest.importorskip("timm")

# Same torch build: timm's outputs repeat to float noise; another CPU or torch may round
# reductions differently, far below the 1e-4 the Flax side is held to.
RTOL = 1e-5


def build(case: str) -> torch.nn.Module:
    """The case's timm model with `timm_cases.state_dict` loaded, in eval mode."""
    from timm.models import resnest, resnet

    spec = tc.CASES[case]["timm"]
    if isinstance(spec, str):
        model = timm.create_model(spec, pretrained=False)
    else:
        kw = dict(spec)
        block = getattr(resnest if kw["block"] == "ResNestBottleneck" else resnet, kw.pop("block"))
        model = resnet.ResNet(block=block, **kw)
    params = {k for k, _ in model.named_parameters()}
    manifest = tc.manifest_of(model.state_dict(), params)
    model.load_state_dict({k: torch.from_numpy(v) for k, v in tc.state_dict(manifest).items()})
    model.manifest = manifest
    return model.eval()


def outputs(case: str, model: torch.nn.Module) -> dict[str, np.ndarray]:
    """``{case}/{size}/fmap`` (NHWC) and ``{case}/{size}/logits`` for the case's sizes."""
    out = {}
    for size in tc.CASES[case]["sizes"]:
        x = torch.from_numpy(tc.inputs(size).transpose(0, 3, 1, 2))
        with torch.no_grad():
            fmap = model.forward_features(x)
            logits = model.forward_head(fmap)
        out[f"{case}/{size}/fmap"] = fmap.permute(0, 2, 3, 1).numpy()
        out[f"{case}/{size}/logits"] = logits.numpy()
    return out


def pool_outputs() -> dict[str, np.ndarray]:
    """torch's ceil-mode avg-down pool (count_include_pad=False) and avd pool (True)."""
    out = {}
    for size in tc.POOL_SIZES:
        xt = torch.from_numpy(tc.pool_input(size).transpose(0, 3, 1, 2))
        down = torch.nn.AvgPool2d(2, 2, ceil_mode=True, count_include_pad=False)(xt)
        avd = torch.nn.AvgPool2d(3, 2, padding=1)(xt)
        out[f"pool/{size}/down"] = down.numpy().transpose(0, 2, 3, 1)
        out[f"pool/{size}/avd"] = avd.numpy().transpose(0, 2, 3, 1)
    return out


@pytest.fixture(scope="module")
def golden():
    return tc.load_golden()


@pytest.mark.parametrize("case", sorted(c for c in tc.CASES if c.startswith("tiny")))
def test_golden_is_timms_output(golden, case):
    model = build(case)
    assert golden["manifest"][case] == model.manifest
    for name, want in outputs(case, model).items():
        assert tc.relative_error(golden["out"][name], want) < RTOL, name


@pytest.mark.slow
@pytest.mark.parametrize("case", ["resnet50", "resnest50d"])
def test_golden_is_timms_output_full_size(golden, case):
    model = build(case)
    assert golden["manifest"][case] == model.manifest
    for name, want in outputs(case, model).items():
        assert tc.relative_error(golden["out"][name], want) < RTOL, name


def test_golden_keys_and_pools_are_timms(golden):
    assert golden["manifest"]["one_block_resnet50"] == build("one_block_resnet50").manifest
    for name, want in pool_outputs().items():
        np.testing.assert_allclose(golden["out"][name], want, atol=1e-7)


def write_golden(path: Path = tc.GOLDEN) -> None:
    manifests, outs = {}, pool_outputs()
    for case in tc.CASES:
        model = build(case)
        manifests[case] = model.manifest
        outs.update(outputs(case, model))
    versions = {"torch": torch.__version__, "timm": timm.__version__}
    tc.save_golden(manifests, outs, versions, path)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB): {sorted(manifests)}, {versions}")


if __name__ == "__main__":
    write_golden()
