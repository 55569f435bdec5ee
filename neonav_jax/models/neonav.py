"""NeoNav: a conditional VAE that imagines the next observation and acts on it.

Wu et al. (AAAI 2020), as described in Yu & Tian (equations 1-4) and the public NeoNav code:

- a shared backbone gives f(x) (current view) and f(g) (goal view), ``[B, D]`` (D = 2048 for the
  full-size backbones);
- the inference network q(z | x, g) and the prior p(z | x, a) are diagonal Gaussians over a
  400-D latent;
- the generator p(x_hat | z) produces either the 64x64 next observation (``"pixel"``: 2-layer MLP
  + 5 transposed convolutions, as the paper says, computed as sub-pixel convs) or the next
  observation's backbone feature (``"feature"``: MLP 400 -> 1024 -> D, as the public code does);
- the action classifier q(a | x, x_hat, a_prev) is a 4-layer MLP over [generator features, f(x),
  previous-action embedding] -> 7 logits.

`PlainNav` is the ablation model A of the paper's Figure 8: the same backbone and classifier with
no generative part.

Images arrive as ``[B, S, S, 3] uint8`` and are normalised inside the model. All backbone
passes of one call (x, g and, in feature mode, the next observation) run as ONE backbone call
over the concatenated batch. BatchNorm statistics live in the ``"batch_stats"`` collection; the
latent sample draws from the ``"latent"`` RNG stream.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

from neonav_jax.models.layers import SubpixelConvTranspose

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "NUM_ACTIONS",
    "ActionClassifier",
    "ConcatDense",
    "DiagonalGaussianHead",
    "Generator",
    "NeoNav",
    "PlainNav",
    "normalize_images",
]

NUM_ACTIONS = 7
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: Transposed-conv layers of the pixel generator; the image side must be a multiple of 2**5.
NUM_DECONV = 5


def normalize_images(
    images: jax.Array,
    mean: Sequence[float] = IMAGENET_MEAN,
    std: Sequence[float] = IMAGENET_STD,
) -> jax.Array:
    """``[..., 3] uint8`` in [0, 255] -> float32 ``(x / 255 - mean) / std`` per channel."""
    x = images.astype(jnp.float32) / 255.0
    return (x - jnp.asarray(mean, jnp.float32)) / jnp.asarray(std, jnp.float32)


def _one_hot_action(action: jax.Array, num_actions: int) -> jax.Array:
    """``[B] int32`` -> ``[B, num_actions] float32``; -1 ("none") gives a zero row."""
    return jax.nn.one_hot(action, num_actions, dtype=jnp.float32)


class DiagonalGaussianHead(nn.Module):
    """A hidden layer over concatenated inputs, then mean and softplus-sigma heads.

    Returns ``(mean [B, latent_dim], sigma [B, latent_dim])`` in float32, sigma > min_sigma.
    """

    hidden_dim: int
    latent_dim: int
    min_sigma: float = 1e-4
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, h: jax.Array) -> tuple[jax.Array, jax.Array]:
        h = nn.relu(nn.Dense(self.hidden_dim, dtype=self.dtype, name="fuse")(h))
        mean = nn.Dense(self.latent_dim, dtype=self.dtype, name="mean")(h)
        raw = nn.Dense(self.latent_dim, dtype=self.dtype, name="sigma")(h)
        sigma = nn.softplus(raw.astype(jnp.float32)) + self.min_sigma
        return mean.astype(jnp.float32), sigma


class Generator(nn.Module):
    """p(x_hat | z): a 2-layer MLP, then (pixel mode) 5 stride-2 transposed convolutions.

    Call with ``z [B, L]`` and the output spec:
    - ``mode="feature"``: ``out_dim`` (the backbone width D); returns ``(x_hat [B, D],
      features [B, D])`` where the features fed to the classifier are x_hat itself.
    - ``mode="pixel"``: ``image_size`` S (a multiple of 32); the MLP maps to
      ``[S/32, S/32, deconv_channels[0]]`` (2048 values at S = 64), the deconvs double the side
      five times to ``[B, S, S, 3]`` (normalised pixels, no output activation). The classifier
      gets the flattened MLP output (2048-D at S = 64), the generator's last dense layer.
    """

    mode: Literal["pixel", "feature"]
    hidden_dim: int = 1024
    deconv_channels: Sequence[int] = (512, 256, 128, 64, 32)
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(
        self, z: jax.Array, *, out_dim: int | None = None, image_size: int | None = None
    ) -> tuple[jax.Array, jax.Array]:
        h = nn.relu(nn.Dense(self.hidden_dim, dtype=self.dtype, name="mlp_0")(z))
        if self.mode == "feature":
            x_hat = nn.Dense(out_dim, dtype=self.dtype, name="mlp_1")(h).astype(jnp.float32)
            return x_hat, x_hat
        if self.mode != "pixel":
            raise ValueError(f"generator mode must be 'pixel' or 'feature', got {self.mode!r}")
        if len(self.deconv_channels) != NUM_DECONV:
            raise ValueError(
                f"deconv_channels needs {NUM_DECONV} entries (the input width of each of the "
                f"{NUM_DECONV} transposed convs), got {tuple(self.deconv_channels)}"
            )
        side = image_size // 2**NUM_DECONV
        c0 = self.deconv_channels[0]
        feats = nn.relu(nn.Dense(side * side * c0, dtype=self.dtype, name="mlp_1")(h))
        x = feats.reshape(z.shape[0], side, side, c0)
        outs = (*self.deconv_channels[1:], 3)
        for i, c in enumerate(outs):
            # nn.ConvTranspose(c, (4, 4), (2, 2), "SAME"), with its params, as a sub-pixel conv
            # (XLA's CPU transposed convs are slow; see layers.py).
            x = SubpixelConvTranspose(c, dtype=self.dtype, name=f"deconv_{i}")(x)
            if i < len(outs) - 1:
                x = nn.relu(x)
        return x.astype(jnp.float32), feats.astype(jnp.float32)


class ConcatDense(nn.Module):
    """`nn.Dense` over the concatenation ``[*inputs, table[index]]``, computed as a sum of one
    product per part; the same params (``kernel [sum of widths, features]``, ``bias``) and the
    same function up to float rounding.

    Two calls on one step share the products of the parts they share: the DAgger action and
    the loss feed the classifier the same f(x) and goal embedding, and XLA computes each
    product once. A part that takes few values (the previous action's embedding: 8 rows)
    comes as ``table [R, E]`` and ``index [B] int32``: its R products are made once and
    gathered. ``inputs`` are ``[B, d_i]``; returns ``[B, features]``.
    """

    features: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, inputs: Sequence[jax.Array], table: jax.Array, index: jax.Array):
        widths = [x.shape[-1] for x in inputs] + [table.shape[-1]]
        init = nn.initializers.lecun_normal()
        kernel = self.param("kernel", init, (sum(widths), self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        kernel, bias = kernel.astype(self.dtype), bias.astype(self.dtype)
        parts, start = [], 0
        for x, w in zip(inputs, widths, strict=False):
            parts.append(jnp.dot(x.astype(self.dtype), kernel[start : start + w]))
            start += w
        parts.append(jnp.dot(table.astype(self.dtype), kernel[start:])[index])
        return sum(parts[1:], parts[0]) + bias


class ActionClassifier(nn.Module):
    """q(a | x, x_hat, a_prev): [gen features, f(x), embed(a_prev)] -> dims... -> 7 logits.

    The previous action (``[B] int32``, -1 = none) is a one-hot (zeros for -1) embedded by a
    ``num_actions -> embed_dim`` dense layer with ReLU. ``inputs`` are concatenated as given,
    the embedding last (`ConcatDense`: the first layer as a sum of per-input products).
    """

    hidden_dims: Sequence[int] = (2048, 1024, 512)
    embed_dim: int = 1024
    num_actions: int = NUM_ACTIONS
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, inputs: Sequence[jax.Array], prev_action: jax.Array) -> jax.Array:
        # The embedding takes 8 values (the 7 actions' one-hots and "none", all zeros): embed
        # those 8 rows and let the first layer gather their products.
        a = self.num_actions
        onehots = jnp.concatenate([jnp.eye(a, dtype=jnp.float32), jnp.zeros((1, a))])
        emb = nn.relu(nn.Dense(self.embed_dim, dtype=self.dtype, name="prev_action")(onehots))
        index = jnp.where((prev_action < 0) | (prev_action >= a), a, prev_action)
        h = ConcatDense(self.hidden_dims[0], self.dtype, name="mlp_0")(
            [x.astype(jnp.float32) for x in inputs], emb.astype(jnp.float32), index
        )
        h = nn.relu(h)
        for i, d in enumerate(self.hidden_dims[1:], start=1):
            h = nn.relu(nn.Dense(d, dtype=self.dtype, name=f"mlp_{i}")(h))
        logits = nn.Dense(self.num_actions, dtype=self.dtype, name="logits")(h)
        return logits.astype(jnp.float32)


class _BackboneMixin:
    """One backbone call over several image batches, split back afterwards; the classifier
    both models build from their ``classifier_dims``, ``hidden_dim`` and ``num_actions``."""

    def _classifier(self) -> ActionClassifier:
        """The action classifier submodule (call it in ``setup``)."""
        return ActionClassifier(
            tuple(self.classifier_dims),
            self.hidden_dim,
            self.num_actions,
            self.dtype,
            name="classifier",
        )

    def _encode(self, images: Sequence[jax.Array], train: bool) -> list[jax.Array]:
        sizes = {tuple(im.shape[1:]) for im in images}
        if len(sizes) != 1:
            raise ValueError(f"all input batches must share one shape, got {sorted(sizes)}")
        b = images[0].shape[0]
        if self.backbone is None:  # precomputed features [B, D] (a frozen encoder's table)
            if images[0].ndim != 2:
                raise ValueError(
                    "a model without a backbone takes features [B, D], got inputs of shape "
                    f"{images[0].shape}; pass a backbone to train on images"
                )
            feats = jnp.concatenate(images, axis=0).astype(jnp.float32)
            if train and self.feature_dropout > 0.0:  # inverted dropout (a setup module)
                keep = 1.0 - self.feature_dropout
                mask = jax.random.bernoulli(self.make_rng("dropout"), keep, feats.shape)
                feats = jnp.where(mask, feats / keep, 0.0)
        else:
            x = normalize_images(jnp.concatenate(images, axis=0), self.pixel_mean, self.pixel_std)
            feats, _ = self.backbone(x, train=train)
            feats = feats.astype(jnp.float32)
        return [feats[i * b : (i + 1) * b] for i in range(len(images))]


class NeoNav(_BackboneMixin, nn.Module):
    """The NeoNav CVAE.

    Attributes:
        backbone: a Flax module following the backbone contract of docs/interfaces.md,
            ``backbone(x [N, S, S, 3] f32, train=bool) -> (features [N, D], feature_map)``;
            its ``dtype`` sets the compute precision (bf16 option).
        generator: ``"pixel"`` (next observation, image side a multiple of 32) or ``"feature"``
            (next observation's backbone feature, target under stop-gradient).
        latent_dim: z width (400 in the paper).
        hidden_dim: width of the embedding / fusion layers (1024).
        classifier_dims: hidden widths of the action classifier (2048, 1024, 512).
        deconv_channels: input width of each of the 5 transposed convs of the pixel generator.
        min_sigma: added to the softplus sigmas.
        classifier_goal: also feed the classifier the goal view's embedding (the q_embed of
            f(g)), a direct route from the goal to the action beside the one through z (the
            paper's classifier sees only x_hat, f(x) and the previous action: False).
        goal_diff: also feed the classifier f(x) - f(g), the difference of the two views'
            features (a direct comparison of where the agent is and where it should be).
        feature_dropout: with ``backbone=None``, dropout on the input features while training
            (RNG stream ``"dropout"``), a regulariser of the frozen-feature path.
        dtype: compute dtype of the heads (outputs are float32).

    With ``backbone=None`` the model takes precomputed features ``[B, D] float32`` (a frozen
    encoder's `env.features.FeatureTable`) wherever it takes images below, and only the
    heads train; the pixel generator then has no image to make, so use ``"feature"``.

    ``__call__(obs, goal, prev_action, action, next_obs=None, *, train, sample=True)`` returns a
    dict of float32 arrays:
        ``logits [B, 7]``, ``x_hat`` (``[B, S, S, 3]`` normalised pixels or ``[B, D]``),
        ``target`` (same shape as x_hat, stop-gradient; absent in pixel mode without
        next_obs), ``q_mean, q_sigma, p_mean, p_sigma, z`` ``[B, latent_dim]``, ``features``
        f(x) ``[B, D]``.
    Inputs: ``obs, goal, next_obs [B, S, S, 3] uint8``, ``prev_action, action [B] int32``
    (prev_action -1 = none). With ``sample=True`` z is a reparameterised draw from q (RNG stream
    ``"latent"``), else the mean of q.
    """

    backbone: nn.Module | None
    generator: Literal["pixel", "feature"] = "pixel"
    latent_dim: int = 400
    hidden_dim: int = 1024
    classifier_dims: Sequence[int] = (2048, 1024, 512)
    deconv_channels: Sequence[int] = (512, 256, 128, 64, 32)
    num_actions: int = NUM_ACTIONS
    min_sigma: float = 1e-4
    pixel_mean: Sequence[float] = IMAGENET_MEAN
    pixel_std: Sequence[float] = IMAGENET_STD
    classifier_goal: bool = False
    goal_diff: bool = False
    feature_dropout: float = 0.0
    dtype: Any = jnp.float32

    def setup(self):
        if self.generator not in ("pixel", "feature"):
            raise ValueError(f"generator must be 'pixel' or 'feature', got {self.generator!r}")
        if self.backbone is None and self.generator == "pixel":
            raise ValueError(
                "a model on precomputed features (backbone=None) has no image to generate: "
                "use generator='feature' (the next view's feature, as NeoNav's public code)"
            )
        dense = lambda name: nn.Dense(self.hidden_dim, dtype=self.dtype, name=name)
        # q(z|x,g): a shared 2048 -> 1024 embedding of both views, concat, fuse, heads.
        self.q_embed = dense("q_embed")
        self.q_head = DiagonalGaussianHead(
            self.hidden_dim, self.latent_dim, self.min_sigma, self.dtype, name="q_head"
        )
        # p(z|x,a): the current view 2048 -> 1024, the action one-hot 7 -> 1024, concat, heads.
        self.p_obs = dense("p_obs")
        self.p_action = dense("p_action")
        self.p_head = DiagonalGaussianHead(
            self.hidden_dim, self.latent_dim, self.min_sigma, self.dtype, name="p_head"
        )
        self.gen = Generator(
            self.generator, self.hidden_dim, tuple(self.deconv_channels), self.dtype, name="gen"
        )
        self.classifier = self._classifier()

    # -- pieces -----------------------------------------------------------------------------
    def posterior(self, fx: jax.Array, fg: jax.Array) -> tuple[jax.Array, jax.Array]:
        """q(z | x, g) from features ``[B, D]`` -> ``(mean, sigma) [B, latent_dim]``."""
        hx = nn.relu(self.q_embed(fx))
        hg = nn.relu(self.q_embed(fg))
        return self.q_head(jnp.concatenate([hx, hg], axis=-1).astype(jnp.float32))

    def prior(self, fx: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array]:
        """p(z | x, a) from f(x) ``[B, D]`` and the action ``[B] int32``."""
        hx = nn.relu(self.p_obs(fx))
        ha = nn.relu(self.p_action(_one_hot_action(action, self.num_actions)))
        return self.p_head(jnp.concatenate([hx, ha], axis=-1).astype(jnp.float32))

    def _latent(self, mean: jax.Array, sigma: jax.Array, sample: bool) -> jax.Array:
        if not sample:
            return mean
        noise = jax.random.normal(self.make_rng("latent"), mean.shape, mean.dtype)
        return mean + sigma * noise

    def _generate_and_classify(self, z, fx, fg, prev_action, image_size):
        if self.generator == "pixel" and image_size % 2**NUM_DECONV:
            raise ValueError(
                f"the pixel generator needs an image side that is a multiple of "
                f"{2**NUM_DECONV}, got {image_size}; use generator='feature' for other sizes"
            )
        x_hat, gen_feats = self.gen(z, out_dim=fx.shape[-1], image_size=image_size)
        inputs = [gen_feats, fx]
        if self.classifier_goal:
            inputs.append(nn.relu(self.q_embed(fg)).astype(jnp.float32))
        if self.goal_diff:
            inputs.append(fx - fg)
        logits = self.classifier(inputs, prev_action)
        return x_hat, logits

    # -- entry points -----------------------------------------------------------------------
    def __call__(
        self,
        obs: jax.Array,
        goal: jax.Array,
        prev_action: jax.Array,
        action: jax.Array,
        next_obs: jax.Array | None = None,
        *,
        train: bool = False,
        sample: bool = True,
    ) -> dict[str, jax.Array]:
        images = [obs, goal]
        if self.generator == "feature":
            if next_obs is None:
                raise ValueError("generator='feature' needs next_obs (its feature is the target)")
            if self.backbone is not None:  # else next_obs is the feature (never dropped out)
                images.append(next_obs)
        feats = self._encode(images, train)
        fx, fg = feats[0], feats[1]
        q_mean, q_sigma = self.posterior(fx, fg)
        p_mean, p_sigma = self.prior(fx, action)
        z = self._latent(q_mean, q_sigma, sample)
        x_hat, logits = self._generate_and_classify(z, fx, fg, prev_action, obs.shape[1])
        out = dict(
            logits=logits,
            x_hat=x_hat,
            q_mean=q_mean,
            q_sigma=q_sigma,
            p_mean=p_mean,
            p_sigma=p_sigma,
            z=z,
            features=fx,
        )
        if self.generator == "feature":
            target = feats[2] if self.backbone is not None else next_obs.astype(jnp.float32)
            out["target"] = jax.lax.stop_gradient(target)
        elif next_obs is not None:
            target = normalize_images(next_obs, self.pixel_mean, self.pixel_std)
            out["target"] = jax.lax.stop_gradient(target)
        return out

    def act(
        self,
        obs: jax.Array,
        goal: jax.Array,
        prev_action: jax.Array,
        *,
        sample: bool = False,
    ) -> jax.Array:
        """Closed-loop inference: z from q(z|x,g) (its mean, or a draw with ``sample=True``
        from the ``"latent"`` stream), x_hat generated, ``logits [B, 7]`` from the classifier.
        Backbone in inference mode (BatchNorm running statistics)."""
        fx, fg = self._encode([obs, goal], train=False)
        q_mean, q_sigma = self.posterior(fx, fg)
        z = self._latent(q_mean, q_sigma, sample)
        _, logits = self._generate_and_classify(z, fx, fg, prev_action, obs.shape[1])
        return logits


class PlainNav(_BackboneMixin, nn.Module):
    """Ablation model A (Figure 8): backbone + classifier over [f(x), f(g), embed(a_prev)]
    (and f(x) - f(g) with ``goal_diff``).

    Same call signature as `NeoNav` (``action``, ``next_obs`` and ``sample`` are accepted and
    ignored); ``__call__`` returns ``{"logits": [B, 7], "features": [B, D]}``.
    """

    backbone: nn.Module | None
    hidden_dim: int = 1024
    classifier_dims: Sequence[int] = (2048, 1024, 512)
    num_actions: int = NUM_ACTIONS
    pixel_mean: Sequence[float] = IMAGENET_MEAN
    pixel_std: Sequence[float] = IMAGENET_STD
    goal_diff: bool = False
    feature_dropout: float = 0.0
    dtype: Any = jnp.float32

    def setup(self):
        self.classifier = self._classifier()

    def __call__(
        self,
        obs: jax.Array,
        goal: jax.Array,
        prev_action: jax.Array,
        action: jax.Array | None = None,
        next_obs: jax.Array | None = None,
        *,
        train: bool = False,
        sample: bool = True,
    ) -> dict[str, jax.Array]:
        del action, next_obs, sample
        fx, fg = self._encode([obs, goal], train)
        return dict(logits=self.classifier(self._inputs(fx, fg), prev_action), features=fx)

    def _inputs(self, fx, fg):
        return [fx, fg, fx - fg] if self.goal_diff else [fx, fg]

    def act(self, obs, goal, prev_action, *, sample: bool = False) -> jax.Array:
        """``logits [B, 7]`` in inference mode (``sample`` is ignored)."""
        del sample
        fx, fg = self._encode([obs, goal], train=False)
        return self.classifier(self._inputs(fx, fg), prev_action)
