"""What the sweep configs share (a helper module, not a sweep of its own)."""

import ml_collections


def over_seeds(base: ml_collections.ConfigDict, seeds=(0, 1, 2)) -> ml_collections.ConfigDict:
    """A sweep of the run config `base` over `seeds` (the one vmapped axis), every group with
    every seed; the caller adds the groups."""
    c = ml_collections.ConfigDict()
    c.base = base
    c.axes = ml_collections.ConfigDict(dict(seed=list(seeds)))
    c.combine = "product"
    return c


def on_validation(c: ml_collections.ConfigDict) -> ml_collections.ConfigDict:
    """Run config `c` trained on the "fit" rooms and scored on the "val" rooms (the test
    rooms untouched), evaluated at its end only, a checkpoint half-way."""
    c.data.train_split = "fit"
    c.data.test_split = "val"
    c.eval_every = 0
    c.checkpoint_every = c.total_steps // 2
    return c


def frozen_seeds(base: ml_collections.ConfigDict) -> ml_collections.ConfigDict:
    """`over_seeds` of a frozen-feature run: the three runs vmapped in one scan (no
    convolution in the step) and each also scored on 200 episodes in its training rooms."""
    c = over_seeds(base)
    c.run_by_run = False
    c.train_rooms_episodes = 200
    return c


def variant_groups(*variants: str) -> ml_collections.ConfigDict:
    """One group per model variant, named after it: ``name -> ("model.variant=name",)``."""
    return ml_collections.ConfigDict({v: (f"model.variant={v}",) for v in variants})


def only_group(sweep: ml_collections.ConfigDict, name: str) -> ml_collections.ConfigDict:
    """`sweep` with its group `name` alone (its seeds, budget and episodes unchanged): one
    row of a larger sweep, run by itself."""
    sweep.groups = ml_collections.ConfigDict({name: sweep.groups[name]})
    return sweep
