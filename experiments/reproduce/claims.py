"""The paper's claims, each checked on our runs: "held" where the 95 % interval of every
difference it states lies on the paper's side of zero, "did not hold" where one lies on the
other side, "inconclusive" otherwise (`intervals`: Welch t intervals over seeds),
"no counterpart here" where the paper's data has none in this world (what stands in is
named), "not comparable" where our figure cannot mean what the paper's does (the reason is
given), and "not measured" where a run is missing."""

from __future__ import annotations

from experiments import paper_numbers as paper
from experiments.reproduce.intervals import INCONCLUSIVE, difference, fmt_difference, verdict
from experiments.reproduce.tables import NM, fmt_seconds, fmt_stat, markdown_table

__all__ = ["claims", "claims_markdown", "VERDICTS"]

#: A claim on data this world has no counterpart of (the AVD's Exit target).
NO_COUNTERPART = "no counterpart here"
#: A claim whose figure here cannot carry its meaning (the reason is in the row).
NOT_COMPARABLE = "not comparable"
VERDICTS = ("held", "did not hold", INCONCLUSIVE, NO_COUNTERPART, NOT_COMPARABLE, NM)

#: Why Figure 12's seconds per episode decide nothing here.
TIME_NOT_COMPARABLE = (
    "not comparable: the paper's seconds are a robot's time to finish an episode; ours are a "
    "batched evaluation's wall clock divided by its episodes, set by the batch size and by "
    "whatever shared the device, not by the policy (path lengths: Figure 10 and 11 rows)"
)


def _point(value: float) -> dict:
    """A fixed number (a threshold) as a stat: one value, no spread."""
    return {"mean": float(value), "std": 0.0, "n": 1, "fixed": True}


def _compare(pairs, digits: int = 1) -> tuple[str, str]:
    """``(differences_text, verdict)`` of "a > b for every (a, b)" (stats; None = missing)."""
    pairs = list(pairs)
    if not pairs or any(a is None or b is None for a, b in pairs):
        return "", NM
    diffs = [difference(a, b) for a, b in pairs]
    text = "; ".join(fmt_difference(d, digits) for d in diffs)
    return text, verdict(diffs)


def _improved_over_neonav(data: dict, keys, metric: str, *, named: bool = True):
    """``(ours_text, diffs_text, verdict)`` of "the improved model's `metric` is above NeoNav's
    at every key" in one table's data (``data[method]["ours"][key][metric]``); the text names
    each key unless ``named`` is False."""
    pairs = [(data["Improved"]["ours"][k][metric], data["NeoNav"]["ours"][k][metric]) for k in keys]
    text = "; ".join(
        (f"{k} " if named else "") + f"{fmt_stat(a)} vs {fmt_stat(b)}"
        for k, (a, b) in zip(keys, pairs, strict=True)
    )
    return (text, *_compare(pairs))


def claims(tables: dict) -> list[dict]:
    """The paper's claims, each checked on our means: "held", "did not hold" or "not measured"
    (an input is missing). Returns dicts with claim, paper, ours, verdict."""
    t1, t2 = tables["table1"]["data"], tables["table2"]["data"]
    t3, t4 = tables["table3"]["data"], tables["table4"]["data"]
    f8, f8a = tables["fig8"]["data"]["ablations"], tables["fig8"]["data"]["methods"]
    f9, f10 = tables["fig9"]["data"], tables["fig10"]["data"]
    f11, f12 = tables["fig11"]["data"], tables["fig12"]["data"]
    out = []

    def add(claim, paper_text, ours_text, diffs_text, result):
        out.append(
            {
                "claim": claim,
                "paper": paper_text,
                "ours": ours_text,
                "difference": diffs_text,
                "verdict": result,
            }
        )

    acc = {m: v["ours"]["average"] for m, v in t1.items()}
    others = [m for m in acc if m != "Improved"]
    add(
        "Table 1: the improved model has the highest average navigation accuracy",
        "92.3 vs 78.6-84.2",
        ", ".join(f"{m} {fmt_stat(t1[m]['ours']['average'])}" for m in acc),
        *_compare((acc["Improved"], acc[m]) for m in others),
    )
    add(
        "Table 1: NeoNav's average navigation accuracy is above RW, TD-A3C and GLA3C",
        "84.2 vs 78.6, 79.0, 81.7",
        ", ".join(
            f"{m} {fmt_stat(t1[m]['ours']['average'])}" for m in ("NeoNav", "RW", "TD-A3C", "GLA3C")
        ),
        *_compare((acc["NeoNav"], acc[m]) for m in ("RW", "TD-A3C", "GLA3C")),
    )
    add(
        "Table 2: the improved model's average SR is above NeoNav's (the paper's KITTI rooms; "
        "here the held-out iTHOR rooms by room type)",
        "17.3 vs 16.7",
        *_improved_over_neonav(t2, ["average"], "sr", named=False),
    )
    add(
        "Table 2: the improved model's SPL is above NeoNav's in all four room types (KITTI in "
        "the paper; the held-out iTHOR rooms here)",
        "11.1/5.5/7.0/10.1 vs 10.6/5.3/5.9/9.6",
        *_improved_over_neonav(t2, paper.ROOM_TYPES, "spl"),
    )
    mapped = ("Refrigerator", "Table", "Couch")
    add(
        "Table 3: the improved model's SR is above NeoNav's for Refrigerator, Table and Couch "
        "(100 steps; the paper's AVD targets, here the same categories in the held-out iTHOR "
        "rooms)",
        "36.8/14.8/12.6 vs 32.7/13.7/11.8",
        *_improved_over_neonav(t3, mapped, "sr"),
    )
    add(
        "Table 3: the improved model's average SR is above NeoNav's (100 steps; AVD in the "
        "paper, the three iTHOR targets here)",
        "21.89 vs 21.13",
        *_improved_over_neonav(t3, ["Avg"], "sr", named=False),
    )
    add(
        "Table 3: the improved model's SR for the Exit target (AVD)",
        "32.3",
        "iTHOR rooms have no exit target; Refrigerator, Table and Couch stand in (rows above)",
        "",
        NO_COUNTERPART,
    )
    add(
        "Table 4: the improved model's average SR is above NeoNav's within 1000 steps",
        "20.72 vs 20.02",
        *_improved_over_neonav(t4, ["Avg"], "sr", named=False),
    )
    add(
        "Table 4: the improved model's SPL is above NeoNav's for every target within 1000 steps "
        "(Refrigerator, Table, Couch)",
        "better on each target",
        *_improved_over_neonav(t4, mapped, "spl"),
    )
    add(
        "Figure 8(b): AUC rises from A (plain) to B (NeoNav) to D (the full model)",
        "64.8 < 78.3 < 92.1",
        " < ".join(f"{m} {fmt_stat(f8[m]['ours'])}" for m in ("A", "B", "D")),
        *_compare(
            [
                (f8["B"]["ours"], f8["A"]["ours"]),
                (f8["D"]["ours"], f8["B"]["ours"]),
            ]
        ),
    )
    add(
        "Figure 8(a): the improved model's AUC is above RW, TD-A3C, GLA3C and NeoNav",
        "+27.3, +13.9, +10.4, +9.5 points",
        ", ".join(f"{m} {fmt_stat(v['ours'])}" for m, v in f8a.items()),
        *_compare(
            (f8a["Improved"]["ours"], f8a[m]["ours"]) for m in ("RW", "TD-A3C", "GLA3C", "NeoNav")
        ),
    )
    add(
        "Figure 9: the improved model's training loss ends lower than NeoNav's (the objectives "
        "differ: Sinkhorn vs KL term)",
        "0.1 vs 0.3",
        f"{fmt_stat(f9['Improved']['final'], 3)} vs {fmt_stat(f9['NeoNav']['final'], 3)}",
        *_compare([(f9["NeoNav"]["final"], f9["Improved"]["final"])], 3),
    )
    add(
        "Figure 10: the improved model's average trajectory length ends shorter than NeoNav's",
        "about 10 steps, about 50% shorter",
        f"{fmt_stat(f10['Improved']['final'], 2)} vs {fmt_stat(f10['NeoNav']['final'], 2)}",
        *_compare([(f10["NeoNav"]["final"], f10["Improved"]["final"])], 2),
    )
    for label in ("Baseline", "LSTM-Nav", "HAUSR"):
        a = f11["Improved"]["path_length"]["average"]
        b = f11[label]["path_length"]["average"]
        add(
            f"Figure 11(a): the improved model's average trajectory length is shorter than "
            f"{label}'s ({f11[label]['method']})",
            f"{100 * paper.FIG11['length_gain'][label]:g}% better",
            f"{fmt_stat(a, 2)} vs {fmt_stat(b, 2)}",
            *_compare([(b, a)], 2),
        )
        ra, rb = f11["Improved"]["reward"]["average"], f11[label]["reward"]["average"]
        add(
            f"Figure 11(b): the improved model's average reward is above {label}'s",
            "leads all three",
            f"{fmt_stat(ra, 2)} vs {fmt_stat(rb, 2)}",
            *_compare([(ra, rb)], 2),
        )
    rooms = paper.ROOM_TYPES
    add(
        "Figure 12: the improved model has the lowest collision rate of HAUSR, GLA3C, NeoNav and "
        "improved in every room type",
        "max 0.16 vs 0.20-0.33",
        "; ".join(
            f"{rt}: " + ", ".join(f"{m} {fmt_stat(f12[m]['collision_rate'][rt], 3)}" for m in f12)
            for rt in rooms
        ),
        *_compare(
            (
                (f12[m]["collision_rate"][rt], f12["Improved"]["collision_rate"][rt])
                for rt in rooms
                for m in ("HAUSR", "GLA3C", "NeoNav")
            ),
            3,
        ),
    )

    add(
        "Figure 12: the improved model's collision rate is at most 0.16 in every room type",
        "0.01-0.16",
        ", ".join(f"{rt} {fmt_stat(f12['Improved']['collision_rate'][rt], 3)}" for rt in rooms),
        *_compare(((_point(0.16), f12["Improved"]["collision_rate"][rt]) for rt in rooms), 3),
    )
    times = {m: f12[m]["time_s"]["average"] for m in f12}
    add(
        "Figure 12: the improved model takes the least time per episode of the four",
        "8-17 s, below the others",
        ", ".join(f"{m} {fmt_seconds(t)}" for m, t in times.items()),
        *(("", NM) if None in times.values() else (TIME_NOT_COMPARABLE, NOT_COMPARABLE)),
    )
    return out


def claims_markdown(rows: list[dict]) -> str:
    """The claims as a Markdown table and the count of each verdict."""
    counts = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
    md = markdown_table(
        [
            "claim",
            "paper",
            "ours (mean ± sd over seeds, n)",
            "difference in the paper's direction [95 % t interval]",
            "verdict",
        ],
        [
            [r["claim"], r["paper"], r["ours"], r["difference"] or "-", f"**{r['verdict']}**"]
            for r in rows
        ],
    )
    return md + "\n\n" + ", ".join(f"{n} {v}" for v, n in counts.items()) + "."
