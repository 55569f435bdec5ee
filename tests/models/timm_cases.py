"""timm parity without torch: the cases, their weights made in numpy, and the golden file.

A case is a timm model (built with random weights, nothing downloaded) and the Flax backbone
that should compute the same function. Its weights come from `state_dict`, a seeded numpy
function of the timm model's key and shape list (the *manifest*), so the weights need not be
stored: only the manifest and timm's outputs are, in `GOLDEN`.

- `python tests/models/test_backbone_timm.py` (torch and timm installed: `pip install -e
  '.[torch]'`) builds each timm model, loads `state_dict(manifest)` into it and writes GOLDEN.
- tests/models/test_backbone_golden.py (no torch) holds the Flax backbones to GOLDEN.
- tests/models/test_backbone_timm.py (skipped without torch) holds GOLDEN to timm itself.

Not collected by pytest (no ``test_`` prefix); both test modules import it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden" / "timm.npz"
BATCH = 2
POOL_SIZES = (4, 5, 6, 7, 9)  # odd and even sides: ceil mode's last window and its padding

# name -> timm model, Flax backbone, input sizes. Tiny: the full models' code paths at 1/8
# width, at 64x64 and at sizes whose maps are odd (80: 20 -> 10 -> 5 -> 3; 45: 12 -> 6 -> 3 ->
# 2), where the ceil-mode avg-down shortcut and the avd pooling must agree in size and value.
# "timm" is either a `timm.create_model` name or `ResNet(**kwargs)` with `block` named.
CASES: dict[str, dict] = {
    "tiny_resnet50": dict(
        timm=dict(
            block="Bottleneck", layers=[2, 1, 1, 1], channels=(8, 16, 32, 64), num_classes=10
        ),
        flax=("resnet50", dict(width=8, stage_sizes=(2, 1, 1, 1), stem_width=64, num_classes=10)),
        sizes=(64, 80, 45),
    ),
    "tiny_resnest50": dict(
        timm=dict(
            block="ResNestBottleneck",
            layers=[2, 1, 1, 1],
            stem_type="deep",
            stem_width=8,
            avg_down=True,
            channels=(8, 16, 32, 64),
            block_args=dict(radix=2, avd=True, avd_first=False),
            num_classes=10,
        ),
        flax=("resnest50", dict(width=8, stage_sizes=(2, 1, 1, 1), stem_width=8, num_classes=10)),
        sizes=(64, 80, 45),
    ),
    # timm's full models with their 1000-class heads (parameter counts compared too).
    "resnet50": dict(timm="resnet50", flax=("resnet50", dict(num_classes=1000)), sizes=(64, 80)),
    "resnest50d": dict(
        timm="resnest50d", flax=("resnest50", dict(num_classes=1000)), sizes=(64, 80)
    ),
    # Only its keys: the import's refusals of a module that does not fit.
    "one_block_resnet50": dict(
        timm=dict(block="Bottleneck", layers=[1, 1, 1, 1], channels=(8, 16, 32, 64)),
        flax=None,
        sizes=(),
    ),
}


def manifest_of(state_dict, parameters: set[str]) -> list[list]:
    """``[[key, shape, is_parameter], ...]`` of a torch state dict, in its order."""
    return [[k, list(v.shape), k in parameters] for k, v in state_dict.items()]


def state_dict(manifest: list[list], seed: int = 0) -> dict[str, np.ndarray]:
    """Random weights for a timm ResNet/ResNeSt, from its manifest alone.

    Convs and linears: He-normal over fan-out (timm's init). BatchNorm: scale in [0.5, 1.5),
    shift and running mean ~ N(0, 0.1), running variance in [0.5, 1.5): fresh statistics would
    make every BN nearly the identity and hide a mapping mistake. Biases ~ N(0, 0.1). A 1-D
    ``weight`` is always a BN scale in these models (conv and linear weights are 4-D and 2-D).
    """
    rng = np.random.default_rng(seed)
    out: dict[str, np.ndarray] = {}
    for key, shape, _ in manifest:
        leaf = key.rsplit(".", 1)[1]
        if leaf == "num_batches_tracked":
            out[key] = np.zeros(shape, np.int64)
            continue
        if leaf in ("running_var",) or (leaf == "weight" and len(shape) == 1):
            v = rng.uniform(0.5, 1.5, shape)
        elif leaf in ("running_mean", "bias"):
            v = 0.1 * rng.standard_normal(shape)
        elif len(shape) == 4:  # [O, I/g, kh, kw]
            v = rng.standard_normal(shape) * np.sqrt(2.0 / (shape[0] * shape[2] * shape[3]))
        elif len(shape) == 2:  # [O, I]
            v = rng.standard_normal(shape) / np.sqrt(shape[1])
        else:
            raise ValueError(f"no initialiser for {key!r} {shape}")
        out[key] = v.astype(np.float32)
    return out


def inputs(size: int) -> np.ndarray:
    """``[BATCH, size, size, 3]`` float32 in [0, 1), NHWC, seeded by the size."""
    return np.random.default_rng(size).uniform(size=(BATCH, size, size, 3)).astype(np.float32)


def pool_input(size: int) -> np.ndarray:
    """``[2, size, size + 2, 3]`` float32, NHWC: the pooling cases (non-square)."""
    return np.random.default_rng(size).normal(size=(2, size, size + 2, 3)).astype(np.float32)


def load_golden(path: Path = GOLDEN) -> dict:
    """``{"manifest": {case: manifest}, "out": {name: array}, "versions": {...}}``."""
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing: write it with `python tests/models/test_backbone_timm.py` "
            "(needs `pip install -e '.[torch]'`)"
        )
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        return {
            "manifest": meta["manifest"],
            "versions": meta["versions"],
            "out": {k: z[k] for k in z.files if k != "meta"},
        }


def save_golden(manifests: dict, outputs: dict[str, np.ndarray], versions: dict, path=GOLDEN):
    meta = json.dumps({"manifest": manifests, "versions": versions})
    np.savez_compressed(path, meta=np.array(meta), **outputs)


def relative_error(a, b) -> float:
    """``max |a - b| / max |b|`` in float64."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.abs(a - b).max() / np.abs(b).max())
