"""The NeoNav objectives: equation (4) (KL) and equation (11) (Sinkhorn), as pure functions.

    J = alpha * recon + beta * D(q(z|x,g), p(z|x,a)) + gamma * CE(labels, q(a|x, x_hat, a_prev))

with D = KL(q || p) in closed form (equation 4) or the debiased Sinkhorn divergence between K
reparameterised samples of q and of p (equation 11, through ott-jax). Every term is a mean over
the batch of per-example values.

- recon: mean squared error over all dimensions of x_hat against the target (normalised pixels
  of the next observation, or its backbone feature), the target under stop-gradient.
- KL: summed over the latent dimensions.
- Sinkhorn: ``S_eps(X, Y) = OT_eps(X, Y) - (OT_eps(X, X) + OT_eps(Y, Y)) / 2`` with uniform
  weights over the K points, cost ``|x - y|^2`` (squared Euclidean, no 1/2), OT_eps the
  entropic cost including the ``eps * KL(P | a b^T)`` term: POT's
  ``ot.solve_sample(X, Y, reg=eps, debias=True).value``. epsilon is absolute (a float, traced
  fine) unless ``relative_epsilon`` says otherwise.
- CE against the multi-hot optimal-action labels ``[B, 7] bool``; two readings:
  ``"soft"`` (default): cross-entropy against the normalised multi-hot,
  ``-sum_a (l_a / sum l) log p_a``: every optimal action gets equal target mass (the usual
  soft-label CE); ``"set"``: ``-log sum_{a optimal} p_a``, the likelihood that the chosen
  action is optimal, which lets the policy put its mass on any one optimal action.
  Rows with no optimal action contribute 0 to either.

`make_loss_fn(model, ...)` binds a model and the static options and returns
``loss_fn(params, batch, key, weights, batch_stats=None, *, train=True) -> (loss, Aux)``;
`LossWeights` is a pytree of arrays, so ``jax.vmap(loss_fn, in_axes=(None, None, None, 0))``
sweeps (alpha, beta, gamma, epsilon) inside one program.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "Aux",
    "LossWeights",
    "action_accuracy",
    "action_cross_entropy",
    "gaussian_kl",
    "generative_mask_of",
    "latent_sinkhorn",
    "make_loss_fn",
    "objective",
    "reconstruction",
    "sample_gaussian",
    "sinkhorn_divergence",
]

Divergence = Literal["kl", "sinkhorn", "none"]
CEMode = Literal["soft", "set"]


class LossWeights(NamedTuple):
    """The weights of J; defaults: the paper's alpha, beta, gamma = 0.01, 0.0001, 1.

    epsilon: the Sinkhorn entropic regularisation (absolute, in units of the squared-Euclidean
    latent cost; unused by the KL objective). The paper gives no value; our default 10.0 is
    about 1% of the typical squared distance between samples of a freshly initialised model's
    400-D posterior and prior (sigmas near 0.7), where Sinkhorn converges in tens of
    iterations (``python -m experiments.benchmark loss`` prints the count per epsilon).
    Build with `LossWeights.create(...)` to get float32 arrays (any leading batch shape).
    """

    alpha: jax.Array
    beta: jax.Array
    gamma: jax.Array
    epsilon: jax.Array

    @classmethod
    def create(cls, alpha=0.01, beta=1e-4, gamma=1.0, epsilon=10.0) -> LossWeights:
        return cls(*(jnp.asarray(v, jnp.float32) for v in (alpha, beta, gamma, epsilon)))


class Aux(NamedTuple):
    """Auxiliary output of a loss function: scalar float32 metrics and the new batch stats."""

    metrics: dict[str, jax.Array]
    batch_stats: Any


# -- terms ------------------------------------------------------------------------------------
def reconstruction(x_hat: jax.Array, target: jax.Array) -> jax.Array:
    """Per-example mean squared error ``[B]``; the target is under stop-gradient."""
    target = jax.lax.stop_gradient(target)
    err = jnp.square(x_hat.astype(jnp.float32) - target.astype(jnp.float32))
    return jnp.mean(err.reshape(err.shape[0], -1), axis=-1)


def gaussian_kl(
    q_mean: jax.Array, q_sigma: jax.Array, p_mean: jax.Array, p_sigma: jax.Array
) -> jax.Array:
    """KL(q || p) of diagonal Gaussians, summed over the last axis: ``[..., L] -> [...]``.

    ``sum log(sp/sq) + (sq^2 + (mq - mp)^2) / (2 sp^2) - 1/2``.
    """
    var_ratio = jnp.square(q_sigma / p_sigma)
    mean_term = jnp.square((q_mean - p_mean) / p_sigma)
    return 0.5 * jnp.sum(var_ratio + mean_term - 1.0 - jnp.log(var_ratio), axis=-1)


def sinkhorn_divergence(
    x: jax.Array,
    y: jax.Array,
    epsilon: jax.Array | float,
    *,
    relative_epsilon: Literal["mean", "std"] | None = None,
    threshold: float = 1e-3,
    max_iterations: int = 2000,
    use_danskin: bool = True,
) -> jax.Array:
    """Debiased Sinkhorn divergence between two uniform point clouds ``[K, L]``, ``[M, L]``.

    Squared-Euclidean cost (no 1/2); equals POT's ``ot.solve_sample(x, y, reg=epsilon,
    debias=True).value``. Differentiable in x and y: by Danskin's theorem by default (the
    converged potentials held fixed, exact for the value's gradient at the optimum and half
    the cost of a 256-example step's term here), or ``use_danskin=False`` by ott-jax's
    implicit differentiation; epsilon may be traced. ``relative_epsilon="mean"|"std"``
    multiplies epsilon by the mean / std of the x-y cost matrix (shared by the x-x and y-y
    terms). Returns a scalar.
    """
    # Imported here: ott-jax takes ~2 s to import (jaxopt, scipy.stats), which every process
    # paid, though only the Sinkhorn variants call it.
    from ott.geometry import pointcloud
    from ott.tools import sinkhorn_divergence as ott_sd

    solve_kwargs = dict(threshold=threshold, max_iterations=max_iterations, use_danskin=use_danskin)
    geom_kwargs = {}
    if relative_epsilon is not None:
        geom_kwargs["relative_epsilon"] = relative_epsilon
    value, _ = ott_sd.sinkhorn_divergence(  # ott-jax 0.6 returns (value, output)
        pointcloud.PointCloud,
        x,
        y,
        epsilon=epsilon,
        solve_kwargs=solve_kwargs,
        **geom_kwargs,
    )
    return value


def sample_gaussian(key: jax.Array, mean: jax.Array, sigma: jax.Array, k: int) -> jax.Array:
    """K reparameterised draws: ``[B, L]`` -> ``[B, K, L]``."""
    noise = jax.random.normal(key, (mean.shape[0], k, mean.shape[-1]), mean.dtype)
    return mean[:, None, :] + sigma[:, None, :] * noise


def latent_sinkhorn(
    key: jax.Array,
    q_mean: jax.Array,
    q_sigma: jax.Array,
    p_mean: jax.Array,
    p_sigma: jax.Array,
    epsilon: jax.Array | float,
    *,
    num_samples: int = 16,
    common_noise: bool = True,
    **sinkhorn_kwargs: Any,
) -> jax.Array:
    """Per-example Sinkhorn divergence ``[B]`` between K samples of q and K samples of p.

    ``common_noise=True`` (default): both clouds push the SAME K standard-normal draws
    through their reparameterisations, ``x_k = mu_q + s_q e_k``, ``y_k = mu_p + s_p e_k``,
    so the estimate is ``S_eps(T_q # m_K, T_p # m_K)`` for one empirical measure ``m_K``:
    exactly 0 (value and gradient) at q == p, positive otherwise, ``|mu_q - mu_p|^2`` for a
    pure mean shift, and ``-> S_eps(q, p)`` of equation (11) as K grows. With independent
    draws (``False``) two K-point clouds of the SAME Gaussian are far apart in 64-400
    dimensions: the value grows with the sigmas, so descent shrinks both sigmas instead of
    matching q to p (fixed in 397fe98; tests/test_losses.py measures it).
    """
    kq, kp = jax.random.split(key)
    xs = sample_gaussian(kq, q_mean, q_sigma, num_samples)
    ys = sample_gaussian(kq if common_noise else kp, p_mean, p_sigma, num_samples)
    fn = lambda x, y: sinkhorn_divergence(x, y, epsilon, **sinkhorn_kwargs)
    return jax.vmap(fn)(xs, ys)


def action_cross_entropy(logits: jax.Array, labels: jax.Array, mode: CEMode = "soft") -> jax.Array:
    """Per-example CE ``[B]`` of ``logits [B, A]`` against multi-hot ``labels [B, A] bool``.

    ``"soft"``: CE against ``labels / sum(labels)``; ``"set"``: ``-log sum_{optimal} p``.
    Rows without any optimal action give 0.
    """
    logp = jax.nn.log_softmax(logits.astype(jnp.float32), axis=-1)
    lab = labels.astype(jnp.float32)
    count = jnp.sum(lab, axis=-1)
    valid = count > 0
    if mode == "soft":
        ce = -jnp.sum(lab * logp, axis=-1) / jnp.maximum(count, 1.0)
    elif mode == "set":
        masked = jnp.where(labels.astype(bool), logp, -jnp.inf)
        masked = jnp.where(valid[:, None], masked, 0.0)  # keep invalid rows finite
        ce = -jax.scipy.special.logsumexp(masked, axis=-1)
    else:
        raise ValueError(f"ce mode must be 'soft' or 'set', got {mode!r}")
    return jnp.where(valid, ce, 0.0)


def action_accuracy(logits: jax.Array, labels: jax.Array) -> jax.Array:
    """Per-example ``[B]`` float: 1 where the argmax action is one of the optimal ones."""
    pred = jnp.argmax(logits, axis=-1)
    return jnp.take_along_axis(labels.astype(jnp.float32), pred[:, None], axis=-1)[:, 0]


# -- totals -----------------------------------------------------------------------------------
def _masked_mean(values: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of ``values [B]`` over ``mask [B] bool`` (0 where the mask is empty)."""
    m = mask.astype(jnp.float32)
    return jnp.sum(jnp.where(mask, values, 0.0)) / jnp.maximum(jnp.sum(m), 1.0)


def generative_mask_of(labels: jax.Array, action: jax.Array) -> jax.Array:
    """``[B] bool``: the taken ``action [B] int`` is among the optimal ``labels [B, 7] bool``."""
    a = jnp.clip(action.astype(jnp.int32), 0, labels.shape[-1] - 1)
    return jnp.take_along_axis(labels.astype(bool), a[:, None], axis=-1)[:, 0]


def objective(
    outputs: Mapping[str, jax.Array],
    labels: jax.Array,
    key: jax.Array,
    weights: LossWeights,
    *,
    divergence: Divergence = "kl",
    ce: CEMode = "soft",
    num_samples: int = 16,
    common_noise: bool = True,
    sinkhorn_kwargs: Mapping[str, Any] | None = None,
    recon_mask: jax.Array | None = None,
    generative_mask: jax.Array | None = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """J of equation (4) (``divergence="kl"``) or (11) (``"sinkhorn"``) from model outputs.

    ``divergence="none"`` (ablation A, a model without generative part): J = gamma * CE.
    ``recon_mask [B] bool``: examples whose next observation is known (False at an episode's
    last transition); the reconstruction term averages over those only.
    ``generative_mask [B] bool``: examples whose taken action is one the expert would take
    (`generative_mask_of`). The prior p(z|x,a) and the next observation come from the taken
    action, so where the learner drove (DAgger) with a wrong move they describe that mistake;
    NeoNav conditions both on the expert's action. Reconstruction and divergence average over
    these examples only; the cross-entropy (expert labels) over all.
    Returns ``(J scalar, metrics)`` with batch means of every term.
    """
    w = LossWeights(*(jnp.asarray(v, jnp.float32) for v in weights))
    ce_b = action_cross_entropy(outputs["logits"], labels, ce)
    acc = action_accuracy(outputs["logits"], labels)
    metrics = {"ce": jnp.mean(ce_b), "accuracy": jnp.mean(acc)}
    total = w.gamma * metrics["ce"]
    if divergence == "none":
        metrics["loss"] = total
        return total, metrics
    b = ce_b.shape[0]
    gen = jnp.ones((b,), bool) if generative_mask is None else generative_mask.astype(bool)
    rec = gen if recon_mask is None else jnp.logical_and(gen, recon_mask.astype(bool))
    recon = _masked_mean(reconstruction(outputs["x_hat"], outputs["target"]), rec)
    q = (outputs["q_mean"], outputs["q_sigma"])
    p = (outputs["p_mean"], outputs["p_sigma"])
    if divergence == "kl":
        div_b = gaussian_kl(*q, *p)
    elif divergence == "sinkhorn":
        div_b = latent_sinkhorn(
            key,
            *q,
            *p,
            w.epsilon,
            num_samples=num_samples,
            common_noise=common_noise,
            **dict(sinkhorn_kwargs or {}),
        )
    else:
        raise ValueError(f"divergence must be 'kl', 'sinkhorn' or 'none', got {divergence!r}")
    div = _masked_mean(div_b, gen)
    total = w.alpha * recon + w.beta * div + total
    metrics.update(
        {
            "recon": recon,
            divergence: div,
            "q_sigma": jnp.mean(outputs["q_sigma"]),
            "p_sigma": jnp.mean(outputs["p_sigma"]),
            "loss": total,
        }
    )
    return total, metrics


def make_loss_fn(
    model: Any,
    *,
    divergence: Divergence = "kl",
    ce: CEMode = "soft",
    num_samples: int = 16,
    common_noise: bool = True,
    sample_latent: bool = True,
    sinkhorn_kwargs: Mapping[str, Any] | None = None,
) -> Callable[..., tuple[jax.Array, Aux]]:
    """Bind a model (`NeoNav` or `PlainNav`) and static options into a pure loss function.

    Returns ``loss_fn(params, batch, key, weights, batch_stats=None, *, train=True) ->
    (J, Aux(metrics, batch_stats))``. ``batch`` follows the training-batch contract of
    docs/interfaces.md (obs, goal, prev_action, action, labels, next_obs). With ``train=True``
    the BatchNorm statistics are updated and returned (an empty dict when the model has none);
    with ``train=False`` running statistics are used and returned unchanged. ``key`` is split
    into the latent draw of the model and the Sinkhorn samples. Use with
    ``jax.value_and_grad(loss_fn, has_aux=True)``.
    """

    def loss_fn(params, batch, key, weights, batch_stats=None, *, train: bool = True):
        k_model, k_div = jax.random.split(key)
        variables = {"params": params}
        if batch_stats:
            variables["batch_stats"] = batch_stats
        args = (batch["obs"], batch["goal"], batch["prev_action"], batch["action"])
        kwargs = dict(next_obs=batch.get("next_obs"), train=train, sample=sample_latent)
        # "dropout": the feature-dropout regulariser of models on precomputed features
        rngs = {"latent": k_model, "dropout": jax.random.fold_in(k_model, 1)}
        if train:
            outputs, updates = model.apply(
                variables, *args, **kwargs, rngs=rngs, mutable=["batch_stats"]
            )
            new_stats = updates.get("batch_stats", {})
        else:
            outputs = model.apply(variables, *args, **kwargs, rngs=rngs)
            new_stats = batch_stats if batch_stats is not None else {}
        total, metrics = objective(
            outputs,
            batch["labels"],
            k_div,
            weights,
            divergence=divergence,
            ce=ce,
            num_samples=num_samples,
            common_noise=common_noise,
            sinkhorn_kwargs=sinkhorn_kwargs,
            recon_mask=batch.get("next_valid"),
            generative_mask=generative_mask_of(batch["labels"], batch["action"]),
        )
        return total, Aux(metrics, new_stats)

    return loss_fn
