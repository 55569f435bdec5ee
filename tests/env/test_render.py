"""`render.cast_fused` against a brute-force numpy slab test: the nearest valid box, the first
index on a tie (what `jnp.argmin` returned before its two min-reductions), -1 on a miss."""

import jax.numpy as jnp
import numpy as np

from neonav_jax.env import render


def _nearest(center, half, valid, origin, dirs):
    t_best, ids = np.full(len(dirs), np.inf), np.full(len(dirs), -1)
    for r, d in enumerate(dirs):
        for k in range(len(center)):
            if not valid[k]:
                continue
            with np.errstate(divide="ignore"):
                t1 = (center[k] - half[k] - origin) / d
                t2 = (center[k] + half[k] - origin) / d
            near, far = np.minimum(t1, t2).max(), np.maximum(t1, t2).min()
            if far >= max(near, 0.0):
                t = near if near >= 0 else far
                if t < t_best[r]:  # strict: the first index keeps a tie
                    t_best[r], ids[r] = t, k
    return t_best, ids


def test_cast_fused_is_the_nearest_valid_box_first_index_on_ties():
    center = np.array([[5.0, 0, 0], [3.0, 0, 0], [3.0, 0, 0], [1.0, 0, 0], [0, 4.0, 0]], np.float32)
    half = np.full_like(center, 0.5)
    valid = np.array([True, True, True, False, True])  # box 3, the nearest on +x, is padding
    origin = np.zeros(3, np.float32)
    rng = np.random.default_rng(0)
    dirs = np.concatenate(
        [
            [[1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [1.0, 0.05, 0.02]],  # tie, box 4, misses
            rng.normal(size=(60, 3)),
        ]
    ).astype(np.float32)
    t, ids = render.cast_fused(*map(jnp.asarray, (center, half, valid, origin, dirs)))
    want_t, want_ids = _nearest(center, half, valid, origin, dirs)
    np.testing.assert_array_equal(np.asarray(ids), want_ids)
    np.testing.assert_allclose(np.asarray(t), want_t, rtol=1e-6)
    assert list(np.asarray(ids)[:4]) == [1, 4, -1, 1]  # box 1 before its twin 2; a miss is -1
    assert 0 < (want_ids >= 0).mean() < 1  # the random rays both hit and miss
