"""The driver (`neonav_jax.train.loop.run`) on a toy algorithm: no model, so what is tested is
the loop's own bookkeeping at the cost of one tiny compile."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import ml_collections

from neonav_jax.options import decode
from neonav_jax.train import loop


def _toy(finish, calls: list) -> loop.Algorithm:
    """A carry counting steps; each chunk of 2 steps adds 2 and reports a loss per step."""

    @jax.jit
    def chunk(c, start):
        x = c["x"] + 2.0
        return {"x": x}, {"loss": jnp.stack([x - 1.0, x])}

    def counted(c, start):
        calls.append(int(start))
        return chunk(c, start)

    return loop.Algorithm(
        name="toy",
        carry={"x": jnp.zeros(())},
        chunk=counted,
        to_items=lambda c: {"state": c},
        from_items=lambda items: items["state"],
        summarise=lambda m: {"loss": float(m["loss"][-1])},
        postfix=lambda s: {},
        frames_per_step=1,
        evaluate=None,
        finish=finish,
    )


def test_ctrl_c_in_the_final_evaluation_is_a_clean_stop_and_a_rerun_only_evaluates(
    tmp_path, capsys
):
    config = ml_collections.ConfigDict(
        dict(total_steps=4, steps_per_chunk=2, checkpoint_every=2, eval_every=0,
             keep_checkpoints=2, tensorboard=False)
    )  # fmt: skip
    paths = loop.Paths.single(tmp_path)

    def interrupted(c, step, writers, summaries):
        raise KeyboardInterrupt

    calls: list = []
    out = loop.run(_toy(interrupted, calls), decode(config), paths, resume=False)
    assert out == {"interrupted_at": 4} and calls == [0, 2]
    said = capsys.readouterr().out
    assert "interrupted during the final evaluation at step 4" in said
    assert str(tmp_path / "checkpoints" / "4") in said

    def evaluated(c, step, writers, summaries):
        return {"x": float(c["x"]), "step": step}

    calls.clear()
    out = loop.run(_toy(evaluated, calls), decode(config), paths, resume=True)
    assert out == {"x": 4.0, "step": 4}  # the final carry, restored; no chunk run again
    assert calls == []
