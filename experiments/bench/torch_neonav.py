"""The PyTorch peer of the NeoNav training step, for `experiments/bench/train.py`.

Not a benchmark suite (no ``run``); imported only when torch is. The model follows
`neonav_jax.models.neonav.NeoNav` in pixel-generator mode layer by layer (docs/model.md):

- backbone: timm ``resnet50`` / ``resnest50d`` (built with ``pretrained=False``, no head:
  ``num_classes=0`` gives the 2048-D pooled feature), or `CSPResNeSt` below (CSP-ResNeSt-50 has
  no timm model; this one is built from timm's ``ResNestBottleneck`` on our channel plan, and
  its parameter count equals the Flax model's). ONE backbone call over ``cat[obs, goal]``.
- q(z|x,g), p(z|x,a), the pixel generator (MLP, 5 transposed convs 4x4/2), the 4-layer
  classifier over [generator features, f(x), embed(a_prev)], and the loss
  ``J = alpha * MSE + beta * KL + gamma * soft-CE`` with the paper's weights.

Images come in as ``[B, S, S, 3] uint8`` (as the JAX model's) and are normalised on the device.
Layout: the model and its image inputs in ``channels_last``; the generator's reshape is NCHW
(a permutation of the JAX model's NHWC reshape, the same function class and cost).
"""

from __future__ import annotations

from collections.abc import Sequence

import timm
import torch
import torch.nn.functional as F
from timm.models.resnest import ResNestBottleneck
from timm.models.resnet import Bottleneck, ResNet
from torch import nn

NUM_ACTIONS = 7
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
FULL_STAGES = (3, 4, 6, 3)


def _conv_bn_relu(cin: int, cout: int, k: int, stride: int = 1) -> list[nn.Module]:
    return [
        nn.Conv2d(cin, cout, k, stride, padding=k // 2, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    ]


class CSPStage(nn.Module):
    """`neonav_jax.models.backbones.csp.CSPStage` in torch: pool (stride 2), entry 1x1, split,
    ResNeSt blocks on the second half, partial 1x1, concat (3c/2), fuse 1x1."""

    def __init__(self, cin: int, c: int, depth: int, stride: int, radix: int = 2):
        super().__init__()
        self.pool = (
            nn.AvgPool2d(2, stride, ceil_mode=True, count_include_pad=False)
            if stride > 1
            else nn.Identity()
        )
        self.entry = nn.Sequential(*_conv_bn_relu(cin, c, 1))
        self.blocks = nn.Sequential(
            *[ResNestBottleneck(c // 2, c // 8, radix=radix, base_width=64) for _ in range(depth)]
        )
        self.partial = nn.Sequential(*_conv_bn_relu(c // 2, c, 1))
        self.fuse = nn.Sequential(*_conv_bn_relu(3 * c // 2, c, 1))
        self.half = c // 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.entry(self.pool(x))
        bypass, main = x[:, : self.half], x[:, self.half :]
        main = self.partial(self.blocks(main))
        return self.fuse(torch.cat([bypass, main], dim=1))


class CSPResNeSt(nn.Module):
    """CSP-ResNeSt-50 (docs/backbones.md's channel plan): deep stem + 3x3/2 max-pool, four
    `CSPStage`s, global average pool. Returns the pooled ``[B, 4 * width * 8]`` feature."""

    def __init__(
        self,
        stage_sizes: Sequence[int] = FULL_STAGES,
        width: int = 64,
        stem_width: int | None = None,
        radix: int = 2,
    ):
        super().__init__()
        sw = stem_width or width // 2
        self.stem = nn.Sequential(
            *_conv_bn_relu(3, sw, 3, 2),
            *_conv_bn_relu(sw, sw, 3),
            *_conv_bn_relu(sw, 2 * sw, 3),
            nn.MaxPool2d(3, 2, 1),
        )
        stages, cin = [], 2 * sw
        for s, n in enumerate(stage_sizes):
            c = 4 * width * 2**s
            stages.append(CSPStage(cin, c, n, 1 if s == 0 else 2, radix))
            cin = c
        self.stages = nn.Sequential(*stages)
        self.num_features = cin
        for m in self.modules():  # timm's zero_init_last, as the Flax model
            if isinstance(m, ResNestBottleneck):
                m.zero_init_last()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x)).mean(dim=(2, 3))


def make_backbone(
    name: str,
    *,
    width: int = 64,
    stage_sizes: Sequence[int] = FULL_STAGES,
    stem_width: int | None = None,
) -> nn.Module:
    """The torch backbone of a `neonav_jax` backbone name, with the same size kwargs.

    Full size: ``timm.create_model("resnet50" | "resnest50d", num_classes=0)``; other widths
    and depths build timm's `ResNet` class with the same block types (the tiny test models).
    """
    stage_sizes = list(stage_sizes)
    full = width == 64 and tuple(stage_sizes) == FULL_STAGES and stem_width is None
    channels = tuple(width * 2**s for s in range(4))
    if name == "resnet50":
        if stem_width not in (None, 64):  # timm's 7x7 stem is always 64 wide
            raise ValueError(f"timm's ResNet stem is 64 wide, got stem_width={stem_width}")
        if full:
            return timm.create_model("resnet50", pretrained=False, num_classes=0)
        return ResNet(
            block=Bottleneck,
            layers=stage_sizes,
            channels=channels,
            num_classes=0,
        )
    if name == "resnest50":
        if full:
            return timm.create_model("resnest50d", pretrained=False, num_classes=0)
        return ResNet(
            block=ResNestBottleneck,
            layers=stage_sizes,
            channels=channels,
            stem_type="deep",
            stem_width=stem_width or width // 2,
            avg_down=True,
            base_width=64,
            cardinality=1,
            block_args=dict(radix=2, avd=True, avd_first=False),
            num_classes=0,
        )
    if name == "csp_resnest50":
        return CSPResNeSt(stage_sizes, width, stem_width)
    raise ValueError(f"no torch peer for backbone {name!r}")


class GaussianHead(nn.Module):
    def __init__(self, din: int, hidden: int, latent: int, min_sigma: float = 1e-4):
        super().__init__()
        self.fuse, self.mean, self.sigma = (
            nn.Linear(din, hidden),
            nn.Linear(hidden, latent),
            nn.Linear(hidden, latent),
        )
        self.min_sigma = min_sigma

    def forward(self, h):
        h = F.relu(self.fuse(h))
        return self.mean(h).float(), F.softplus(self.sigma(h).float()) + self.min_sigma


class TorchNeoNav(nn.Module):
    """NeoNav, pixel generator (see the module docstring). ``forward(batch)`` returns
    ``(J, metrics)`` for a training batch of the JAX contract (torch tensors on one device)."""

    def __init__(
        self,
        backbone: nn.Module,
        *,
        image_size: int = 64,
        latent_dim: int = 400,
        hidden_dim: int = 1024,
        classifier_dims: Sequence[int] = (2048, 1024, 512),
        deconv_channels: Sequence[int] = (512, 256, 128, 64, 32),
        weights: tuple[float, float, float] = (0.01, 1e-4, 1.0),
    ):
        super().__init__()
        if image_size % 32:
            raise ValueError(f"the pixel generator needs a multiple of 32, got {image_size}")
        self.backbone = backbone
        d = backbone.num_features
        h, lat = hidden_dim, latent_dim
        self.q_embed = nn.Linear(d, h)
        self.q_head = GaussianHead(2 * h, h, lat)
        self.p_obs, self.p_action = nn.Linear(d, h), nn.Linear(NUM_ACTIONS, h)
        self.p_head = GaussianHead(2 * h, h, lat)
        self.side, self.c0 = image_size // 32, deconv_channels[0]
        self.gen_mlp0 = nn.Linear(lat, h)
        self.gen_mlp1 = nn.Linear(h, self.side * self.side * self.c0)
        outs = (*deconv_channels[1:], 3)
        layers: list[nn.Module] = []
        for i, (cin, cout) in enumerate(zip(deconv_channels, outs, strict=True)):
            layers.append(nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1))
            if i < len(outs) - 1:
                layers.append(nn.ReLU(inplace=True))
        self.deconv = nn.Sequential(*layers)
        self.cls_embed = nn.Linear(NUM_ACTIONS, h)
        dims = [self.side * self.side * self.c0 + d + h, *classifier_dims]
        mlp: list[nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            mlp += [nn.Linear(a, b), nn.ReLU(inplace=True)]
        mlp.append(nn.Linear(dims[-1], NUM_ACTIONS))
        self.classifier = nn.Sequential(*mlp)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
        self.weights = weights

    def normalize(self, images: torch.Tensor) -> torch.Tensor:
        """``[B, S, S, 3] uint8`` -> ``[B, 3, S, S]`` float32 channels_last, ImageNet-normalised."""
        x = images.permute(0, 3, 1, 2).float().div_(255.0)
        return ((x - self.mean) / self.std).contiguous(memory_format=torch.channels_last)

    @staticmethod
    def one_hot(a: torch.Tensor) -> torch.Tensor:
        """``[B]`` int, -1 = none -> ``[B, 7]`` float, a zero row for -1 (as the JAX model)."""
        return F.one_hot(a.long().clamp(min=0), NUM_ACTIONS).float() * (a >= 0).float()[:, None]

    def outputs(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        b = batch["obs"].shape[0]
        x = self.normalize(torch.cat([batch["obs"], batch["goal"]], dim=0))
        feats = self.backbone(x).float()
        fx, fg = feats[:b], feats[b:]
        hq = torch.cat([F.relu(self.q_embed(fx)), F.relu(self.q_embed(fg))], dim=-1)
        q_mean, q_sigma = self.q_head(hq)
        hp = torch.cat(
            [F.relu(self.p_obs(fx)), F.relu(self.p_action(self.one_hot(batch["action"])))], -1
        )
        p_mean, p_sigma = self.p_head(hp)
        z = q_mean + q_sigma * torch.randn_like(q_mean)
        g = F.relu(self.gen_mlp1(F.relu(self.gen_mlp0(z))))
        g_map = g.view(b, self.c0, self.side, self.side)
        x_hat = self.deconv(g_map.contiguous(memory_format=torch.channels_last)).float()
        emb = F.relu(self.cls_embed(self.one_hot(batch["prev_action"])))
        logits = self.classifier(torch.cat([g.float(), fx, emb.float()], dim=-1)).float()
        return dict(
            logits=logits,
            x_hat=x_hat,
            q_mean=q_mean,
            q_sigma=q_sigma,
            p_mean=p_mean,
            p_sigma=p_sigma,
        )

    def forward(self, batch: dict[str, torch.Tensor]):
        out = self.outputs(batch)
        alpha, beta, gamma = self.weights
        with torch.no_grad():
            target = self.normalize(batch["next_obs"])
        recon = torch.mean((out["x_hat"] - target) ** 2)
        var_ratio = (out["q_sigma"] / out["p_sigma"]) ** 2
        mean_term = ((out["q_mean"] - out["p_mean"]) / out["p_sigma"]) ** 2
        kl = (0.5 * (var_ratio + mean_term - 1.0 - torch.log(var_ratio)).sum(-1)).mean()
        labels = batch["labels"].float()
        count = labels.sum(-1)
        logp = F.log_softmax(out["logits"], dim=-1)
        ce_b = -(labels * logp).sum(-1) / count.clamp(min=1.0)
        ce = torch.where(count > 0, ce_b, torch.zeros_like(ce_b)).mean()
        total = alpha * recon + beta * kl + gamma * ce
        return total, {"recon": recon, "kl": kl, "ce": ce}


def num_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def make_train_step(
    model: TorchNeoNav,
    *,
    lr: float = 3e-4,
    grad_clip: float | None = 1.0,
    bf16: bool = False,
    compile: bool = False,
):
    """``step(batch) -> loss`` (a 0-d tensor, not synchronised): zero_grad, forward under bf16
    autocast when ``bf16``, backward, ``clip_grad_norm_``, Adam (fused on CUDA) — the torch
    counterpart of the config's ``clip_by_global_norm`` + ``adam`` optax chain."""
    device = next(model.parameters()).device
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=lr, fused=device.type == "cuda")
    forward = torch.compile(model) if compile else model

    def step(batch):
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            loss, _ = forward(batch)
        loss.backward()
        if grad_clip:
            torch.nn.utils.clip_grad_norm_(params, grad_clip, foreach=True)
        opt.step()
        return loss.detach()

    return step
