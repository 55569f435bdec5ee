"""The paper's tables and figures from our runs, beside the paper's own numbers, and a
claim-by-claim verdict.

    python -m experiments.reproduce --results RESULTS [--out OUT] [--fig11-baseline neonav]
    python -m experiments.reproduce run --cpu --workdir W   # train every run, then this

RESULTS is any folder holding run workdirs at any depth: single runs (`experiments.train`),
baseline runs (the same layout), sweeps (`experiments.sweep`, whose runs are single-run
workdirs under `W/<group>/<run>/`). A workdir is a folder with `config.json` and
`eval/tables.json`; its method is its `config.model.variant`, and several workdirs of one
variant (seeds) are averaged, the spread shown as ± one standard deviation (ddof 1) with the
number of runs. Extra step budgets come from `eval/test-step<N>-max<M>/tables.json`
(`experiments.evaluate --max-steps 1000` or a sweep's `extra_eval_max_steps`).

Writes OUT/reproduction.md (every table, ours beside the paper's), OUT/claims.md (held / did
not hold / not measured), OUT/results.json and OUT/fig8.png ... fig12.png. The paper's numbers
come only from `experiments.paper_numbers`; a missing input gives "not measured", never a
number.

Metric readings: "navigation accuracy" (Table 1) is our action accuracy (the share of actions
among the expert's optimal ones); AUC is the area under success rate against step budget;
"average reward" (Figure 11) is the episode return rebuilt from the episode records with the
run's reward parameters; "time" (Figure 12) is our wall time per episode of the batched
evaluation, not comparable in seconds with the paper's robot.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from experiments.cli import Parser
from experiments.reproduce.claims import claims, claims_markdown
from experiments.reproduce.figures import draw_figures
from experiments.reproduce.runs import load_results
from experiments.reproduce.tables import build_tables

__all__ = ["reproduce", "main"]


def reproduce(
    results: str | Path, out: str | Path, fig11_baseline: str = "NeoNav", figures: bool = True
) -> dict:
    """Load `results`, build every table and the claims, write them under `out`."""
    runs = load_results(results)
    tables = build_tables(runs, fig11_baseline=fig11_baseline)
    rows = claims(tables)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections = [
        "# The paper's tables on our world",
        f"Runs read from `{results}`: "
        + (", ".join(f"{m} ({len(p)})" for m, p in tables["runs"].items()) or "none")
        + ". Ours: mean ± sd over runs (n); paper: as printed (experiments/paper_numbers.py).",
    ]
    titles = {
        "table1": "Table 1: navigation accuracy % (ours: action accuracy)",
        "table2": "Table 2: SR % / SPL % per room type",
        "table3": "Table 3: SR % / SPL % per target, 100 steps",
        "table4": "Table 4: SR % / SPL % per target, 1000 steps",
        "fig8": "Figure 8: AUC %",
        "fig9": "Figure 9: training loss",
        "fig10": "Figure 10: average trajectory length against training frames",
        "fig11": f"Figure 11: trajectory length / average reward (Baseline = {fig11_baseline})",
        "fig12": "Figure 12: collision rate / wall seconds per episode",
        "baseline_curves": "The learned baselines while training (baselines.png)",
        "generalisation": "Held-out rooms against training rooms (SR % over episodes)",
    }
    for k, title in titles.items():
        sections += [f"## {title}", tables[k]["markdown"]]
    (out / "reproduction.md").write_text("\n\n".join(sections) + "\n")
    (out / "claims.md").write_text("# Claim by claim\n\n" + claims_markdown(rows) + "\n")
    data = {k: v.get("data") for k, v in tables.items() if isinstance(v, dict) and "data" in v}
    (out / "results.json").write_text(
        json.dumps({"tables": data, "claims": rows, "runs": tables["runs"]}, indent=1, default=str)
    )
    if figures:
        draw_figures(tables, out)
    return {"tables": tables, "claims": rows}


def main(argv: list[str] | None = None) -> int:
    """``python -m experiments.reproduce --results ...`` (the ``run`` subcommand is
    `stages.main`; `experiments.reproduce.__main__` picks between them)."""
    p = Parser(prog="python -m experiments.reproduce", description=__doc__)
    p.add_argument("--results", required=True, help="folder holding run workdirs")
    p.add_argument("--out", default=None, help="default: RESULTS/reproduction")
    p.add_argument(
        "--fig11-baseline",
        default="NeoNav",
        help="which method the paper's 'Baseline' of Figure 11 is (default NeoNav)",
    )
    p.add_argument("--no-figures", action="store_true")
    a = p.parse_args(argv)
    if not Path(a.results).is_dir():
        print(f"error: --results {a.results} is not a folder", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else Path(a.results) / "reproduction"
    res = reproduce(a.results, out, a.fig11_baseline, figures=not a.no_figures)
    print(claims_markdown(res["claims"]))
    print(
        f"\nwrote {out}/reproduction.md, claims.md, results.json"
        + ("" if a.no_figures else ", fig8-fig12.png, baselines.png")
    )
    return 0
