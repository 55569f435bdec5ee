"""Renderer-free observations: camera rays cast against the scene's boxes.

Two casters with one semantics, returning per ray the planar depth ``t`` (distance along the
camera's forward axis; +inf on a miss) and the index of the box hit (-1 on a miss):

- `cast_fused`: a pure-JAX slab test of every ray against every box at once (``[R, K]``
  elementwise work and a min-reduction over boxes, which XLA fuses into one loop; the only
  gathers happen once per image, outside the ray-box loop).
- `cast_mjx`: `mujoco.mjx.ray` over an `mjx.Model` built from a template of K box geoms plus an
  agent body (with a joint: MJX needs a DoF; excluded from the rays through `bodyexclude`) and a
  material (mjx.ray fails without one). Scenes are batched through the Model's `geom_pos`,
  `geom_size`, `geom_rgba` fields; padding boxes get alpha 0, which mjx.ray skips.

Both follow mjx.ray's box semantics: a ray that starts inside a box hits the exit face. `shade`
turns (t, id) into RGB (category palette colour, lit by face normal and dimmed by distance),
depth in metres and semantic category ids.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "camera_dirs",
    "cast_fused",
    "mjx_template",
    "cast_mjx",
    "shade",
    "LIGHT_DIR",
    "AMBIENT",
    "FOG_DISTANCE",
]

LIGHT_DIR = np.array([0.4, 0.3, 0.866], np.float32) / np.linalg.norm([0.4, 0.3, 0.866])
AMBIENT = 0.35  # share of a colour that needs no light
FOG_DISTANCE = 6.0  # metres at which a colour has lost half of its distance-dependent part
_EPS = 1e-9


def camera_dirs(yaw: jax.Array, size: int, fov_deg: jax.Array) -> jax.Array:
    """``[S*S, 3] f32`` ray directions (row-major pixels, row 0 at the top), not normalised:
    each has forward component 1, so a hit at ``origin + t * dir`` has planar depth t."""
    half = jnp.tan(jnp.deg2rad(fov_deg) / 2)
    s = (1.0 - 2.0 * (jnp.arange(size, dtype=jnp.float32) + 0.5) / size) * half  # +1 .. -1
    left = jnp.broadcast_to(s[None, :], (size, size))  # column 0 is the leftmost
    up = jnp.broadcast_to(s[:, None], (size, size))  # row 0 is the top
    fwd = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), 0.0])
    lft = jnp.stack([-jnp.sin(yaw), jnp.cos(yaw), 0.0])
    upv = jnp.array([0.0, 0.0, 1.0])
    d = fwd + left[..., None] * lft + up[..., None] * upv
    return d.reshape(size * size, 3)


def _safe_inv(d: jax.Array) -> jax.Array:
    d = jnp.where(jnp.abs(d) < _EPS, jnp.where(d < 0, -_EPS, _EPS), d)
    return 1.0 / d


def cast_fused(
    box_center: jax.Array,
    box_half: jax.Array,
    box_valid: jax.Array,
    origin: jax.Array,
    dirs: jax.Array,
):
    """Ray-box slab tests of R rays against one scene's K boxes.

    Args:
      box_center, box_half: ``[K, 3] f32``; box_valid: ``[K] bool``.
      origin: ``[3] f32`` the camera; dirs: ``[R, 3] f32`` (any length).

    Returns:
      ``(t [R] f32, ids [R] int32)``: the distance in units of |dir| (planar depth for
      `camera_dirs`), +inf / -1 where nothing is hit.
    """
    inv = _safe_inv(dirs)  # [R, 3]
    lo = box_center - box_half - origin  # [K, 3], per image, not per ray
    hi = box_center + box_half - origin
    # One [R, K] plane per axis (no size-3 minor axis to reduce over): XLA fuses the three
    # slabs, the tests and the reductions over K into one loop.
    t_near = t_far = None
    for a in range(3):
        t1 = inv[:, None, a] * lo[None, :, a]
        t2 = inv[:, None, a] * hi[None, :, a]
        near, far = jnp.minimum(t1, t2), jnp.maximum(t1, t2)
        t_near = near if t_near is None else jnp.maximum(t_near, near)
        t_far = far if t_far is None else jnp.minimum(t_far, far)
    hit = box_valid[None] & (t_far >= jnp.maximum(t_near, 0.0))
    t = jnp.where(hit, jnp.where(t_near >= 0.0, t_near, t_far), jnp.inf)
    # argmin's first index, as two plain min-reductions: XLA's CPU argmin (a variadic
    # reduce of value and index) runs as scalar code, 4x slower for the whole view render
    # (the view tables of make train) than these two vectorised passes; t is never NaN.
    t_min = jnp.min(t, axis=-1)
    k = jnp.arange(t.shape[-1], dtype=jnp.int32)
    ids = jnp.min(jnp.where(t == t_min[:, None], k, t.shape[-1]), axis=-1)
    return t_min, jnp.where(jnp.isinf(t_min), -1, ids)


@functools.lru_cache(maxsize=8)
def mjx_template(num_boxes: int):
    """``(mjx.Model, mjx.Data, agent_body_id)``: K box geoms in the world body (geom ids
    0..K-1 in box order), then an agent body with a slide joint and a small sphere."""
    import mujoco
    from mujoco import mjx

    boxes = "\n".join(
        f'    <geom name="box{k}" type="box" size="0.1 0.1 0.1" pos="0 0 {-10 - k}"/>'
        for k in range(num_boxes)
    )
    xml = f"""<mujoco model="neonav_scene_template">
  <asset><material name="m"/></asset>
  <worldbody>
{boxes}
    <body name="agent" pos="0 0 0">
      <joint name="agent_z" type="slide" axis="0 0 1"/>
      <geom name="agent" type="sphere" size="0.1" mass="1"/>
    </body>
  </worldbody>
</mujoco>"""
    mj = mujoco.MjModel.from_xml_string(xml)
    for k in range(num_boxes):
        assert mj.geom(f"box{k}").id == k, "template geoms must be in box order"
    agent = mj.body("agent").id
    with jax.ensure_compile_time_eval():  # concrete arrays even when first called under jit
        m = mjx.put_model(mj)
        d = mjx.make_data(m)
    return m, d, agent


def cast_mjx(
    box_center: jax.Array,
    box_half: jax.Array,
    box_color: jax.Array,
    box_valid: jax.Array,
    origin: jax.Array,
    dirs: jax.Array,
):
    """The same as `cast_fused`, through `mujoco.mjx.ray` (the reference).

    The scene enters through the template Model's geom fields and the Data's geom_xpos /
    geom_xmat (boxes sit in the world body, so no kinematics is needed). Directions are
    normalised for mjx.ray and its metric distance converted back to units of |dir|.
    """
    from mujoco import mjx

    k = box_center.shape[0]
    m, d, agent = mjx_template(k)
    alpha = box_valid.astype(jnp.float32)[:, None]
    pos = jnp.concatenate([box_center, jnp.asarray(m.geom_pos)[k:]], axis=0)
    size = jnp.concatenate([jnp.maximum(box_half, 1e-4), jnp.asarray(m.geom_size)[k:]], axis=0)
    rgba = jnp.concatenate(
        [jnp.concatenate([box_color, alpha], axis=1), jnp.asarray(m.geom_rgba)[k:]], axis=0
    )
    m = m.replace(geom_pos=pos, geom_size=size, geom_rgba=rgba)
    xmat = jnp.broadcast_to(jnp.eye(3), (k + 1, 3, 3))
    d = d.replace(geom_xpos=pos, geom_xmat=xmat)
    norm = jnp.linalg.norm(dirs, axis=-1)
    unit = dirs / norm[:, None]
    dist, gid = jax.vmap(lambda v: mjx.ray(m, d, origin, v, bodyexclude=agent))(unit)
    miss = gid < 0
    t = jnp.where(miss, jnp.inf, dist / norm)
    return t, jnp.where(miss, -1, gid).astype(jnp.int32)


def shade(
    box_center: jax.Array,
    box_half: jax.Array,
    box_color: jax.Array,
    box_category: jax.Array,
    origin: jax.Array,
    dirs: jax.Array,
    t: jax.Array,
    ids: jax.Array,
    size: int,
    max_depth: jax.Array,
):
    """Images from one cast.

    Returns:
      ``rgb [S, S, 3] uint8`` (palette colour * (AMBIENT + (1 - AMBIENT) * |n . LIGHT_DIR|) *
      distance fade; black on a miss), ``depth [S, S] f32`` planar metres (`max_depth` on a
      miss), ``semantic [S, S] int32`` category ids (-1 on a miss).
    """
    hit = ids >= 0
    k = jnp.maximum(ids, 0)
    c, h = box_center[k], box_half[k]  # [R, 3] gathers, once per pixel after the reduction
    tt = jnp.where(hit, t, 0.0)
    p = origin + tt[:, None] * dirs
    q = jnp.abs(p - c) / jnp.maximum(h, 1e-6)
    axis = jnp.argmax(q, axis=-1)  # the face the hit point lies on
    lambert = jnp.abs(jnp.asarray(LIGHT_DIR)[axis])
    light = AMBIENT + (1.0 - AMBIENT) * lambert
    fade = 0.5 + 0.5 / (1.0 + (tt / FOG_DISTANCE) ** 2)
    col = box_color[k] * (light * fade)[:, None]
    col = jnp.where(hit[:, None], col, 0.0)
    rgb = jnp.round(jnp.clip(col, 0.0, 1.0) * 255.0).astype(jnp.uint8).reshape(size, size, 3)
    depth = jnp.where(hit, t, max_depth).astype(jnp.float32).reshape(size, size)
    semantic = jnp.where(hit, box_category[k], -1).astype(jnp.int32).reshape(size, size)
    return rgb, depth, semantic
