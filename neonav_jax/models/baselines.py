"""The paper's learned baselines as actor-critic networks over a shared backbone.

Every network has one call signature, with a leading time axis so that the same code serves a
rollout step (T = 1) and a whole trajectory in the update (the PureJaxRL recurrent pattern):

    carry, out = model.apply(variables, carry, inputs, train=False)

- ``inputs``: `ACInputs` of ``rgb, goal [T, B, S, S, 3] uint8`` (or, for a network built
  with ``backbone=None``, a frozen encoder's features ``[T, B, D] float32``, looked up in a
  feature table: `neonav_jax.tables.features`), ``prev_action [T, B] int32``
  (-1 = none, at an episode's start), ``reset [T, B] bool`` (this step is an episode's first:
  the recurrent state is zeroed before it is used), ``head [T, B] int32`` (which scene-specific
  head; only TD-A3C uses it; `head_index` makes it from a scene's room type).
- ``carry``: the recurrent state, ``model.initialize_carry(B)`` (a pytree of ``[B, ...]``):
  the LSTM state, or TD-A3C's frame history ``[B, history - 1, D]`` (the backbone features of
  the previous views).
- ``out``: `ACOutput` of ``logits [T, B, 7] float32`` and ``value [T, B] float32`` (plus
  HAUSR's ``psi [T, B, d]`` and ``w [T, B, d]`` in ``extras``).

Observation and target views go through the backbone as ONE call over the concatenated batch
(siamese weights), as in `neonav.NeoNav`. Our reading of each paper (../shared/REFERENCE.md):

- `TDA3C` (Zhu et al. 2017): siamese FC shared by the observation's and the target's features
  (2048 -> 512), fusion (1024 -> 512), then scene-specific layers (512 -> 512) with policy and
  value heads. The scene-specific layers are ``num_heads`` stacked heads selected per sample by
  ``inputs.head`` (room type by default, so that test rooms, never seen in training, still have
  a head). As Zhu et al., the observation is the last ``history`` (4) frames, stacked (the
  backbone features of each, 4 x 2048 = 8192 at full size; an episode's first frame repeated
  at its start), and the target is its one view stacked as many times.
- `GLA3C` (the gated-LSTM A3C of House3D, Wu et al. 2018): the target's embedding gates the
  observation's features (sigmoid, element-wise) before an LSTM and gates the LSTM output again
  before the policy and value heads.
- `LSTMNav`: an LSTM over [observation embedding, target embedding, previous action].
- `HAUSR` (Siriwardhana et al. 2018): state and target branches 2048 -> 512 -> 512, an
  LSTM(512) over the state branch (with the target embedding and previous action as inputs),
  universal successor features ``psi(s, g) [d]`` from the LSTM output and the target embedding,
  a target-conditioned reward vector ``w(g) [d]``, and ``V = psi . w``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from neonav_jax.models.backbones import get_backbone
from neonav_jax.models.neonav import IMAGENET_MEAN, IMAGENET_STD, NUM_ACTIONS, normalize_images

__all__ = [
    "ACInputs",
    "ACOutput",
    "BASELINES",
    "GLA3C",
    "HAUSR",
    "LSTMNav",
    "PixelMLP",
    "TDA3C",
    "build_baseline",
    "head_index",
]


class ACInputs(NamedTuple):
    """One batch of time steps; every field has leading axes ``[T, B]``."""

    rgb: jax.Array  # [T, B, S, S, 3] uint8, the current view (or its features [T, B, D])
    goal: jax.Array  # [T, B, S, S, 3] uint8, the target view (or its features [T, B, D])
    prev_action: jax.Array  # [T, B] int32, -1 = none
    reset: jax.Array  # [T, B] bool, first step of an episode
    head: jax.Array  # [T, B] int32, scene-specific head (TD-A3C)


class ACOutput(NamedTuple):
    logits: jax.Array  # [T, B, 7] float32
    value: jax.Array  # [T, B] float32
    extras: dict  # model-specific, [T, B, ...]


def head_index(room_type: jax.Array, num_heads: int) -> jax.Array:
    """The TD-A3C head of a scene: its room type modulo ``num_heads`` (int32, any shape)."""
    return jnp.mod(room_type, num_heads).astype(jnp.int32)


def _one_hot_prev(prev_action: jax.Array, num_actions: int) -> jax.Array:
    """-1 (none) gives the zero vector."""
    return jax.nn.one_hot(prev_action, num_actions, dtype=jnp.float32)


class _ScannedLSTM(nn.Module):
    """An LSTM over ``[T, B, F]`` that zeroes its state where ``reset [T, B]`` is True."""

    features: int

    @functools.partial(
        nn.scan,
        variable_broadcast="params",
        in_axes=0,
        out_axes=0,
        split_rngs={"params": False},
    )
    @nn.compact
    def __call__(self, carry, xs):
        x, reset = xs
        carry = jax.tree_util.tree_map(
            lambda c: jnp.where(reset[:, None], jnp.zeros_like(c), c), carry
        )
        carry, y = nn.OptimizedLSTMCell(self.features, name="cell")(carry, x)
        return carry, y


def _zero_lstm_carry(batch_size: int, features: int):
    # (c, h), the layout of nn.OptimizedLSTMCell; two buffers, so a donated carry can be donated
    return (
        jnp.zeros((batch_size, features), jnp.float32),
        jnp.zeros((batch_size, features), jnp.float32),
    )


class _ActorCritic(nn.Module):
    """Shared pieces: the siamese backbone pass and the policy/value heads."""

    def _features(self, inputs: ACInputs, train: bool) -> tuple[jax.Array, jax.Array]:
        """``(f(x), f(g))``, each ``[T, B, D] float32`` from one backbone call; without a
        backbone the inputs are the features already (a frozen encoder's table)."""
        t, b = inputs.rgb.shape[:2]
        if self.backbone is None:
            if inputs.rgb.ndim != 3:
                raise ValueError(
                    "a baseline without a backbone takes features [T, B, D], got inputs of "
                    f"shape {inputs.rgb.shape}; pass a backbone to train on images"
                )
            return inputs.rgb.astype(jnp.float32), inputs.goal.astype(jnp.float32)
        images = jnp.concatenate(
            [
                inputs.rgb.reshape((t * b,) + inputs.rgb.shape[2:]),
                inputs.goal.reshape((t * b,) + inputs.goal.shape[2:]),
            ],
            axis=0,
        )
        x = normalize_images(images, self.pixel_mean, self.pixel_std)
        feats, _ = self.backbone(x, train=train)
        feats = feats.astype(jnp.float32)
        fx, fg = feats[: t * b], feats[t * b :]
        return fx.reshape(t, b, -1), fg.reshape(t, b, -1)

    def _dense(self, features: int, name: str) -> nn.Dense:
        return nn.Dense(features, dtype=self.dtype, name=name)

    def _heads(self, h: jax.Array) -> tuple[jax.Array, jax.Array]:
        logits = nn.Dense(
            self.num_actions,
            dtype=self.dtype,
            kernel_init=nn.initializers.orthogonal(0.01),
            name="policy",
        )(h)
        value = nn.Dense(1, dtype=self.dtype, name="value")(h)[..., 0]
        return logits.astype(jnp.float32), value.astype(jnp.float32)


class _RecurrentActorCritic(_ActorCritic):
    """The LSTM baselines' shared attributes, carry and recurrent step."""

    backbone: nn.Module | None
    hidden_dim: int = 512
    lstm_dim: int = 512
    num_actions: int = NUM_ACTIONS
    pixel_mean: Sequence[float] = IMAGENET_MEAN
    pixel_std: Sequence[float] = IMAGENET_STD
    dtype: Any = jnp.float32

    def initialize_carry(self, batch_size: int):
        return _zero_lstm_carry(batch_size, self.lstm_dim)

    def _lstm(self, carry, parts: list[jax.Array], inputs: ACInputs):
        """The LSTM over ``[parts..., one-hot previous action]`` (zeroed at resets)."""
        x = jnp.concatenate([*parts, _one_hot_prev(inputs.prev_action, self.num_actions)], -1)
        return _ScannedLSTM(self.lstm_dim, name="lstm")(
            carry, (x.astype(jnp.float32), inputs.reset)
        )


class Siamese(nn.Module):
    """TD-A3C's siamese layer: one dense layer over the stacked observation ``[..., H * D]``
    and over the target repeated H times (Zhu et al. stack the target as they stack frames).

    The params are `nn.Dense`'s on ``H * D`` inputs (the same names, shapes and init), but the
    target's product is ``g @ sum_h K_h`` (the kernel's H row blocks summed): the same value as
    the repeated target's with a quarter of the multiplications. Returns ``(x, g)`` before the
    ReLU, ``[..., features]`` each."""

    features: int
    history: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, stacked: jax.Array, goal: jax.Array) -> tuple[jax.Array, jax.Array]:
        d_in = stacked.shape[-1]
        if d_in != self.history * goal.shape[-1]:
            raise ValueError(f"stacked width {d_in} is not history x goal width {goal.shape}")
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (d_in, self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        k = kernel.astype(self.dtype)
        b = bias.astype(self.dtype)
        x = jnp.dot(stacked.astype(self.dtype), k) + b
        k_goal = k.reshape(self.history, d_in // self.history, self.features).sum(0)
        return x, jnp.dot(goal.astype(self.dtype), k_goal) + b


class TDA3C(_ActorCritic):
    """Target-driven A3C (Zhu et al. 2017); feedforward, scene-specific heads.

    Attributes:
      backbone: a module with the backbone contract of docs/interfaces.md.
      hidden_dim: width of the siamese, fusion and scene layers (512).
      num_heads: number of scene-specific heads; ``inputs.head`` picks one per sample.
      history: frames stacked into the observation (4, Zhu et al.); the backbone must have
        ``num_features`` (the carry's width).
      feature_dim: D of the input features when ``backbone`` is None (the frozen path).
      dtype: compute dtype of the dense layers (outputs are float32).
    """

    backbone: nn.Module | None
    hidden_dim: int = 512
    num_heads: int = 4
    history: int = 4
    feature_dim: int = 0
    num_actions: int = NUM_ACTIONS
    pixel_mean: Sequence[float] = IMAGENET_MEAN
    pixel_std: Sequence[float] = IMAGENET_STD
    dtype: Any = jnp.float32

    def initialize_carry(self, batch_size: int):
        # Never read as is: every episode starts with reset=True, which fills it.
        d = self.feature_dim if self.backbone is None else self.backbone.num_features
        if d <= 0:
            raise ValueError("TDA3C without a backbone needs feature_dim > 0 (the features' D)")
        shape = (batch_size, self.history - 1, d)
        return jnp.zeros(shape, jnp.float32)

    @nn.compact
    def __call__(self, carry, inputs: ACInputs, *, train: bool = False):
        fx, fg = self._features(inputs, train)
        carry, stacked = _stack_frames(carry, fx, inputs.reset)  # [T, B, history * D]
        x, g = Siamese(self.hidden_dim, self.history, self.dtype, name="siamese")(stacked, fg)
        h = jnp.concatenate([nn.relu(x), nn.relu(g)], axis=-1)
        h = nn.relu(self._dense(self.hidden_dim, "fusion")(h))
        # Scene-specific layers: all heads computed, the sample's one selected (cheap for few
        # heads, and no per-sample gather of weight matrices).
        kernel = self.param(
            "scene_kernel",
            nn.initializers.lecun_normal(batch_axis=(0,)),
            (self.num_heads, self.hidden_dim, self.hidden_dim),
        )
        bias = self.param("scene_bias", nn.initializers.zeros, (self.num_heads, self.hidden_dim))
        hs = nn.relu(jnp.einsum("tbi,kio->tbko", h, kernel.astype(h.dtype)) + bias)
        pol_k = self.param(
            "scene_policy_kernel",
            nn.initializers.orthogonal(0.01, column_axis=-1),
            (self.num_heads, self.hidden_dim, self.num_actions),
        )
        pol_b = self.param(
            "scene_policy_bias", nn.initializers.zeros, (self.num_heads, self.num_actions)
        )
        val_k = self.param(
            "scene_value_kernel",
            nn.initializers.lecun_normal(batch_axis=(0,)),
            (self.num_heads, self.hidden_dim, 1),
        )
        val_b = self.param("scene_value_bias", nn.initializers.zeros, (self.num_heads, 1))
        logits_all = jnp.einsum("tbki,kio->tbko", hs, pol_k) + pol_b  # [T, B, K, A]
        value_all = (jnp.einsum("tbki,kio->tbko", hs, val_k) + val_b)[..., 0]  # [T, B, K]
        sel = jax.nn.one_hot(inputs.head, self.num_heads, dtype=logits_all.dtype)  # [T, B, K]
        logits = jnp.einsum("tbko,tbk->tbo", logits_all, sel).astype(jnp.float32)
        value = jnp.sum(value_all * sel, axis=-1).astype(jnp.float32)
        return carry, ACOutput(logits, value, {})


def _stack_frames(history: jax.Array, feats: jax.Array, reset: jax.Array):
    """Slide a window of frames along time: ``history [B, H-1, D]`` (the frames before the
    first step), ``feats [T, B, D]``, ``reset [T, B]`` (at an episode's first step the window
    is that frame repeated). Returns ``(history after the last step, [T, B, H * D])``."""

    def step(hist, xs):
        f, r = xs
        hist = jnp.where(r[:, None, None], jnp.broadcast_to(f[:, None], hist.shape), hist)
        window = jnp.concatenate([hist, f[:, None]], axis=1)  # oldest first
        return window[:, 1:], window.reshape(window.shape[0], -1)

    return jax.lax.scan(step, history.astype(feats.dtype), (feats, reset))


class LSTMNav(_RecurrentActorCritic):
    """An LSTM actor-critic over the observation's and the target's embeddings.

    Attributes:
      backbone: a module with the backbone contract.
      hidden_dim: embedding width (512); lstm_dim: LSTM width (512).
    """

    @nn.compact
    def __call__(self, carry, inputs: ACInputs, *, train: bool = False):
        fx, fg = self._features(inputs, train)
        ex = nn.relu(self._dense(self.hidden_dim, "obs_embed")(fx))
        eg = nn.relu(self._dense(self.hidden_dim, "goal_embed")(fg))
        carry, y = self._lstm(carry, [ex, eg], inputs)
        logits, value = self._heads(y)
        return carry, ACOutput(logits, value, {})


class GLA3C(_RecurrentActorCritic):
    """Gated-LSTM A3C (House3D, Wu et al. 2018): the target gates the features and the LSTM.

    Attributes:
      backbone: a module with the backbone contract.
      hidden_dim: embedding and gate width (512); lstm_dim: LSTM width (256, as House3D).
    """

    lstm_dim: int = 256  # House3D's

    @nn.compact
    def __call__(self, carry, inputs: ACInputs, *, train: bool = False):
        fx, fg = self._features(inputs, train)
        ex = nn.relu(self._dense(self.hidden_dim, "obs_embed")(fx))
        eg = nn.relu(self._dense(self.hidden_dim, "goal_embed")(fg))
        gated = ex * nn.sigmoid(self._dense(self.hidden_dim, "input_gate")(eg))
        carry, y = self._lstm(carry, [gated], inputs)
        y = y * nn.sigmoid(self._dense(self.lstm_dim, "output_gate")(eg))
        logits, value = self._heads(y)
        return carry, ACOutput(logits, value, {})


class HAUSR(_RecurrentActorCritic):
    """Universal successor features with an LSTM (Siriwardhana et al. 2018).

    ``V(s, g) = psi(s, g) . w(g)``: the value head is the dot product of the successor features
    and the target's reward vector, so the value gradient trains both; with the config's
    ``rl.sf_coef`` / ``rl.reward_coef``, psi also learns by TD on the state features phi(s)
    (``extras["phi"]``) and w by regressing the reward on ``phi . w``.

    Attributes:
      backbone: a module with the backbone contract.
      hidden_dim: width of the state and target branches (512, two layers each).
      lstm_dim: LSTM width (512); sf_dim: successor-feature width d (512).
      normalize_phi: phi(s) scaled to unit L2 norm, so that psi, its discounted sum, stays
        within 1 / (1 - gamma) in norm. Unbounded, phi grows under the reward regression,
        the SF targets with it, and the SF loss swamps the clipped gradient
        (docs/baselines.md: the loss went from 1.6 to 99 and the policy collapsed).
    """

    sf_dim: int = 512
    normalize_phi: bool = False

    @nn.compact
    def __call__(self, carry, inputs: ACInputs, *, train: bool = False):
        fx, fg = self._features(inputs, train)
        s = nn.relu(self._dense(self.hidden_dim, "state_0")(fx))
        s = nn.relu(self._dense(self.hidden_dim, "state_1")(s))
        g = nn.relu(self._dense(self.hidden_dim, "target_0")(fg))
        g = nn.relu(self._dense(self.hidden_dim, "target_1")(g))
        carry, y = self._lstm(carry, [s, g], inputs)
        sg = jnp.concatenate([y, g.astype(jnp.float32)], axis=-1)
        psi = nn.relu(self._dense(self.hidden_dim, "psi_0")(sg))
        psi = self._dense(self.sf_dim, "psi")(psi).astype(jnp.float32)
        w = self._dense(self.sf_dim, "w")(g).astype(jnp.float32) / jnp.sqrt(self.sf_dim)
        # phi(s): the state features whose discounted sum psi estimates (its TD target) and
        # whose product with w(g) predicts the reward (`rl.make_update`'s SF losses).
        phi = self._dense(self.sf_dim, "phi")(s).astype(jnp.float32)
        if self.normalize_phi:
            phi = phi * jax.lax.rsqrt(jnp.sum(jnp.square(phi), -1, keepdims=True) + 1e-12)
        value = jnp.sum(psi * w, axis=-1)
        logits = nn.Dense(
            self.num_actions,
            dtype=self.dtype,
            kernel_init=nn.initializers.orthogonal(0.01),
            name="policy",
        )(sg).astype(jnp.float32)
        return carry, ACOutput(logits, value, {"psi": psi, "w": w, "phi": phi})


class PixelMLP(nn.Module):
    """Not a paper baseline: the peer trainer's network (rejax's PPO default), so that our
    trainer can be compared with rejax's on one network (`experiments.peer_ppo`).

    Separate actor and critic MLPs (``num_layers`` x ``hidden_dim``, tanh) over the flattened
    ``[rgb, goal]`` pixels, scaled as the backbones' input; no backbone and no memory (the
    carry is ``[B, 1]`` zeros). Unlike a CNN with global pooling it sees where each pixel is.

    Attributes:
      hidden_dim: width of each hidden layer (rejax: 64; the peer command: 256).
      num_layers: hidden layers per MLP (rejax: 2).
    """

    hidden_dim: int = 256
    num_layers: int = 2
    num_actions: int = NUM_ACTIONS
    pixel_mean: Sequence[float] = IMAGENET_MEAN
    pixel_std: Sequence[float] = IMAGENET_STD
    dtype: Any = jnp.float32

    def initialize_carry(self, batch_size: int):
        # Never read; one column, not zero, since orbax refuses zero-size arrays in a checkpoint.
        return jnp.zeros((batch_size, 1), jnp.float32)

    @nn.compact
    def __call__(self, carry, inputs: ACInputs, *, train: bool = False):
        t, b = inputs.rgb.shape[:2]
        x = jnp.concatenate([inputs.rgb, inputs.goal], axis=-1)  # [T, B, S, S, 6]
        x = normalize_images(x, tuple(self.pixel_mean) * 2, tuple(self.pixel_std) * 2).reshape(
            t, b, -1
        )

        def mlp(name: str):
            h = x
            for i in range(self.num_layers):
                h = nn.tanh(self._dense(name, i)(h))
            return h

        logits = nn.Dense(
            self.num_actions,
            dtype=self.dtype,
            kernel_init=nn.initializers.orthogonal(0.01),
            name="policy",
        )(mlp("actor"))
        value = nn.Dense(1, dtype=self.dtype, name="value")(mlp("critic"))[..., 0]
        return carry, ACOutput(logits.astype(jnp.float32), value.astype(jnp.float32), {})

    def _dense(self, name: str, i: int) -> nn.Dense:
        return nn.Dense(self.hidden_dim, dtype=self.dtype, name=f"{name}_{i}")


BASELINES = {
    "td_a3c": TDA3C,
    "gla3c": GLA3C,
    "lstm_nav": LSTMNav,
    "hausr": HAUSR,
    "pixel_mlp": PixelMLP,
}


def build_baseline(
    variant: str,
    *,
    backbone: str | nn.Module | None = "resnet50",
    backbone_kwargs: dict | None = None,
    feature_dim: int = 0,
    **kwargs,
) -> nn.Module:
    """A baseline by name (a key of `BASELINES`) over a backbone by name or module.

    Args:
      variant: "td_a3c", "gla3c", "lstm_nav", "hausr" or "pixel_mlp" (no backbone).
      backbone: a name for `backbones.get_backbone` (its kwargs in ``backbone_kwargs``, e.g. a
        tiny ``width``/``stage_sizes`` for CPU), a ready module, or None: the network reads
        a frozen encoder's features ``[T, B, feature_dim]`` instead of images.
      feature_dim: D of those features (TD-A3C's frame history needs it); 0 with a backbone.
      **kwargs: the network's own attributes (hidden_dim, lstm_dim, num_heads, ...).
    """
    if variant not in BASELINES:
        raise ValueError(f"unknown baseline {variant!r}; choose one of {sorted(BASELINES)}")
    cls = BASELINES[variant]
    if "backbone" not in cls.__dataclass_fields__:  # PixelMLP reads the pixels itself
        return cls(**kwargs)
    if backbone is None:
        if "feature_dim" in cls.__dataclass_fields__:
            kwargs["feature_dim"] = feature_dim
        return cls(backbone=None, **kwargs)
    if isinstance(backbone, str):
        backbone = get_backbone(backbone, **(backbone_kwargs or {}))
    return cls(backbone=backbone, **kwargs)
