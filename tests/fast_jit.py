"""`jit` for the tests of many-layer graphs: XLA's CPU compile of them dominates test time,
and LLVM at -O0 (no expensive passes) roughly halves it; the numbers are the same program's."""

import functools

import jax

jit = functools.partial(
    jax.jit,
    compiler_options={
        "xla_backend_optimization_level": 0,
        "xla_llvm_disable_expensive_passes": True,
    },
)
