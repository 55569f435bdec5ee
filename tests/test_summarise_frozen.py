"""`experiments.summarise_frozen --runs`: single runs' folders as one row of room-type
averages, mean ± sample standard deviation over the runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import summarise_frozen


def _tables(sr_by_type: dict, spl: float) -> dict:
    by = {t: {"sr": v, "spl": spl} for t, v in sr_by_type.items()}
    return {"learner": {"by_room_type": by}, "random_walk": {"by_room_type": by}}


def _run(path, held: dict, train: dict):
    for sub, t in (("eval", held), ("eval/train", train)):
        (path / sub).mkdir(parents=True)
        (path / sub / "tables.json").write_text(json.dumps(t))
    return path


def test_runs_give_one_row_of_room_type_averages(tmp_path, capsys):
    # Held-out room-type SRs whose averages are 0.2, 0.3 and 0.4 (the mean is not the mean of
    # pooled episodes: the room types weigh the same), training rooms 0.5, 0.6, 0.7.
    runs = [
        _run(tmp_path / f"s{i}", _tables({"a": h - 0.1, "b": h + 0.1}, 0.1), _tables({"a": t}, 0))
        for i, (h, t) in enumerate([(0.2, 0.5), (0.3, 0.6), (0.4, 0.7)])
    ]
    row = summarise_frozen.run_row(runs, "shaped")
    assert row["seeds"] == 3 and row["group"] == "shaped"
    np.testing.assert_allclose(row["sr"], [20, 30, 40])
    np.testing.assert_allclose(row["train_sr"], [50, 60, 70])
    assert summarise_frozen.fmt(row["sr"]) == "30.0 ± 10.0"  # ddof=1 over the runs
    out = tmp_path / "table.md"
    argv = ["--runs", *map(str, runs), "--name", "shaped", "--out", str(out)]
    assert summarise_frozen.main(argv) == 0
    line = "| shaped | 3 | 30.0 ± 10.0 | 10.0 ± 0.0 | 60.0 ± 10.0 | 0.0 ± 0.0 |"
    assert line in capsys.readouterr().out and line in out.read_text()


def test_a_run_without_its_training_room_table_is_named(tmp_path):
    run = _run(tmp_path / "s0", _tables({"a": 0.1}, 0), _tables({"a": 0.1}, 0))
    (run / "eval" / "train" / "tables.json").unlink()
    with pytest.raises(SystemExit, match="s0"):
        summarise_frozen.run_row([run], "x")
    with pytest.raises(SystemExit):  # neither a sweep folder nor --runs
        summarise_frozen.main([])
