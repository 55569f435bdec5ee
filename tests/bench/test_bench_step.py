"""The step suite (experiments/bench/step.py) at --quick sizes: every row timed and placed
under the roofline measured in the same run, ratios against the two reference rows
(components skipped: they compile seven more programs)."""

from __future__ import annotations

import json
import math

from experiments import benchmark


def test_quick_step_suite_writes_rows(tmp_path, monkeypatch):
    saved = []  # what a run cut off after each row would have left on disk

    def save_partial(out, name, result):
        real_save(out, name, result)
        saved.append(json.loads((out / f"{name}-cpu.json").read_text())["result"])

    real_save = benchmark._save_partial
    monkeypatch.setattr(benchmark, "_save_partial", save_partial)
    assert benchmark.main(["step", "--quick", "--no-components", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "step-cpu.json").read_text())
    res = data["result"]
    assert "partial" not in res  # the finished run replaced the partial file
    # One save per finished row, frozen rows first, each with every row before it.
    counts = [(len(s["frozen_rows"]), len(s.get("rows", []))) for s in saved]
    n_frozen, n_rows = len(res["frozen_rows"]), len(res["rows"])
    assert counts == [(i, 0) for i in range(1, n_frozen + 1)] + [
        (n_frozen, i) for i in range(1, n_rows + 1)
    ]
    assert all(s["partial"] and s["ceilings"] == res["ceilings"] for s in saved)
    assert [r["name"] for r in saved[-1]["rows"]] == [r["name"] for r in res["rows"]]
    names = [r["name"] for r in res["rows"]]
    assert names[:3] == ["reference", "default_reference", "view_table"]
    ref, same = res["rows"][0], res["rows"][1]
    assert ref["chunk_loop"] == "scan" and ref["reference_ops"] and ref["speedup"] == 1.0
    assert not same["view_table"] and res["rows"][2]["view_table"]
    assert res["rows"][2]["view_table_mb"] > 0
    ceil = res["ceilings"]
    assert ceil["matmul_gflops"] > 0 and ceil["bandwidth_gbs"] > 0
    for r in res["rows"] + [res["backbone"]]:
        if "frames_per_s" in r:
            assert abs(r["speedup"] - r["frames_per_s"] / ref["frames_per_s"]) < 1e-9
            assert abs(r["speedup_same_model"] - r["frames_per_s"] / same["frames_per_s"]) < 1e-9
            flops = r["flops_per_frame"] * r["num_envs"] * r["steps"]
            want = flops / r["median_chunk_s"] / 1e9
            assert math.isclose(r["achieved_gflops"], want, rel_tol=1e-6)
        # the fractions follow from the achieved rate and the two ceilings
        bound = min(ceil["matmul_gflops"], ceil["bandwidth_gbs"] * r["flops_per_byte"])
        assert math.isclose(r["roofline_fraction"], r["achieved_gflops"] / bound, rel_tol=1e-6)
        assert math.isclose(
            r["matmul_fraction"], r["achieved_gflops"] / ceil["matmul_gflops"], rel_tol=1e-6
        )
        assert r["achieved_gflops"] > 0
    # the view table does the same training with fewer FLOPs (no ray casting)
    assert res["rows"][2]["flops_per_frame"] < same["flops_per_frame"]
    assert not res["rows"][-1]["reference_ops"]
    # tiny.py as it is (host loop, view table) is the view_table row's program: not timed twice
    assert res["rows"][-1]["same_as"] == "view_table"
    assert res["rows"][-1]["frames_per_s"] == res["rows"][2]["frames_per_s"]
    assert "components_ms" not in res
    # the frozen path's rows, timed first, carry their ratio to the end-to-end row of this run
    assert res["frozen_rows"]
    for r in res["frozen_rows"]:
        want = r["frames_per_s"] / res["rows"][-1]["frames_per_s"]
        assert math.isclose(r["vs_end_to_end"], want, rel_tol=1e-9)
