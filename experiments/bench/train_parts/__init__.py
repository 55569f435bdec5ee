"""The parts of the `train` suite (`experiments/bench/train.py`), one module each: `ceilings`
(the device's rates and the renderer's arithmetic), `step` (``step``, ``flops``), `e2e` and
`memory`, over `common` (the configs, the time budget, one learner and compiled step per
config). Helpers, not suites: `experiments.benchmark` runs modules, not subpackages."""
