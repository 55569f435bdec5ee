"""THE PAPER'S NUMBERS: claims transcribed from Yu & Tian, "Deep Learning-Based Visual Navigation
Algorithms for Mobile Robots: A Comprehensive Study" (../shared/reference/, the text version).

These are the paper's claims, never our results. `experiments.reproduce` prints them only in
columns headed "paper", beside what our runs measured. Values are percentages as printed unless
noted; where the text version misprints a value, the reading used here is given with the
printed text in `MISPRINTS`.

The paper reports on AI2-THOR (Tables 1, 2), the Active Vision Dataset (Tables 3, 4, which the
text calls AVD; Table 2's caption says "KITTI"); this project has only the AI2-THOR layouts, so
every comparison is on our iTHOR grid world.
"""

from __future__ import annotations

__all__ = [
    "ROOM_TYPES",
    "TABLE1_ACCURACY",
    "TABLE2_SR_SPL",
    "TABLE3_TARGETS",
    "TABLE3_SR_SPL",
    "TABLE4_TARGETS",
    "TABLE4_SR_SPL",
    "FIG8_AUC",
    "FIG8_AUC_GAIN",
    "FIG9_LOSS",
    "FIG10_TRAJECTORY",
    "FIG11",
    "FIG12",
    "MISPRINTS",
    "TARGET_MAP",
]

#: Our room-type names (neonav_jax.scenes.bank.ROOM_TYPES) for the paper's columns.
ROOM_TYPES = ("kitchen", "living_room", "bedroom", "bathroom")

#: Table 1: navigation accuracy (%) per room type and average, AI2-THOR.
TABLE1_ACCURACY = {
    "RW": (76.1, 72.4, 82.6, 83.3, 78.6),
    "TD-A3C": (78.3, 74.2, 79.2, 84.3, 79.0),
    "GLA3C": (81.4, 77.3, 80.5, 87.6, 81.7),
    "NeoNav": (83.2, 79.7, 83.6, 90.3, 84.2),
    "Improved": (92.9, 89.8, 91.6, 94.9, 92.3),
}

#: Table 2: (SR %, SPL %) per room type (kitchen, living, bed, bath) and average.
TABLE2_SR_SPL = {
    "RW": ((7.0, 3.5), (1.8, 1.0), (2.6, 1.5), (17.9, 8.0), (7.3, 3.5)),
    "TD-A3C": ((11.4, 1.6), (5.6, 0.4), (5.3, 0.7), (24.3, 2.3), (11.7, 1.3)),
    "GLA3C": ((13.1, 3.2), (4.9, 1.1), (5.1, 1.2), (19.3, 7.9), (10.6, 3.4)),
    "NeoNav": ((19.8, 10.6), (11.5, 5.3), (13.6, 5.9), (21.9, 9.6), (16.7, 7.9)),
    "Improved": ((20.7, 11.1), (11.2, 5.5), (14.8, 7.0), (22.6, 10.1), (17.3, 8.5)),
}

#: Table 3 (AVD; the step budget is not stated, we compare with our 100-step evaluation).
TABLE3_TARGETS = ("Exit", "Refrigerator", "Table", "Couch", "Avg")
TABLE3_SR_SPL = {
    "HAUSR": ((21.4, 8.6), (7.2, 1.0), (12.6, 6.1), (14.2, 1.5), (13.35, 1.75)),
    "GLA3C": ((15.5, 4.3), (14.5, 3.3), (6.4, 1.5), (8.4, 1.4), (10.57, 2.35)),
    "NeoNav": ((29.7, 8.6), (32.7, 12.0), (13.7, 3.6), (11.8, 3.2), (21.13, 8.87)),
    "Improved": ((32.3, 9.5), (36.8, 13.25), (14.8, 3.9), (12.6, 3.4), (21.89, 6.22)),
}

#: Table 4 ("within 1000 steps"). The header prints "Exit Refrigerator Table Couch Avg Avg";
#: the rows have six cells, the text speaks of five objectives, and the last cell is the mean
#: of the first five (NeoNav SR: (12.6+30.8+10.7+34.8+11.2)/5 = 20.02), so the fifth column is a
#: fifth, unnamed target.
TABLE4_TARGETS = ("Exit", "Refrigerator", "Table", "Couch", "fifth target (unnamed)", "Avg")
TABLE4_SR_SPL = {
    "HAUSR": ((12.5, 2.0), (22.3, 2.7), (15.3, 1.6), (7.3, 1.1), (13.8, 1.8), (14.24, 1.84)),
    "GLA3C": ((6.3, 1.5), (16.4, 4.4), (8.3, 1.2), (14.6, 3.2), (6.7, 0.9), (10.46, 2.24)),
    "NeoNav": ((12.6, 3.5), (30.8, 8.7), (10.7, 3.0), (34.8, 12.1), (11.2, 2.6), (20.02, 5.98)),
    "Improved": (
        (13.7, 3.4),
        (31.2, 9.2),
        (11.5, 3.3),
        (35.6, 12.13),
        (11.6, 2.84),
        (20.72, 6.17),
    ),
}

#: The paper's target names -> ours (neonav_jax.scenes.categories.TARGETS); None: no such
#: target in the iTHOR rooms ("Exit" is an AVD target).
TARGET_MAP = {"Exit": None, "Refrigerator": "Fridge", "Table": "Table", "Couch": "Sofa"}

#: Figure 8(b): AUC (%) of the ablation models. The text names A (plain navigation network),
#: B (NeoNav) and the research model (D); it gives no value for C.
FIG8_AUC = {"A": 64.8, "B": 78.3, "C": None, "D": 92.1}
#: Figure 8(a): the research model's AUC is this many points higher than each method's.
FIG8_AUC_GAIN = {"RW": 27.3, "TD-A3C": 13.9, "GLA3C": 10.4, "NeoNav": 9.5}

#: Figure 9: training loss before (NeoNav) and after (improved) the improvement.
FIG9_LOSS = {
    "NeoNav": {"max": 2.2, "converged": 0.3, "converged_round": 15},
    "Improved": {"max": None, "converged": 0.1, "converged_round": 5},
}

#: Figure 10: average trajectory length against training frames.
FIG10_TRAJECTORY = {
    "NeoNav": {"converged_frames": 9_000_000, "note": "bathroom 02 at about 5M"},
    "Improved": {"converged_frames": 5_000_000, "converged_length": 10.0},
    "length_reduction": 0.50,  # "reducing it by about approximately 50%"
}

#: Figure 11: the improved model's average trajectory length is better than each model's by
#: this fraction (averaged over the scenes but Bathroom 02); its average reward leads all three
#: (at most about 0.4% in kitchen 02). The paper does not say which model "Baseline" is.
FIG11 = {
    "length_gain": {"Baseline": 0.08, "LSTM-Nav": 0.05, "HAUSR": 0.06},
    "reward_max_gain": 0.004,
}

#: Figure 12: collision rate (a fraction) and time per episode (seconds).
FIG12 = {
    "collision_max": {"HAUSR": 0.33, "GLA3C": 0.25, "NeoNav": 0.20, "Improved": 0.16},
    "collision_min_improved": 0.01,
    "collision_others_bed_bath_above": 0.05,
    "time_s_improved": (8.0, 17.0),
}

#: Where the text version's numbers were read with a correction.
MISPRINTS = {
    "Table 2 RW bath SPL": "printed '8.0.'",
    "Table 2 NeoNav bath SR": "printed '21 9'",
    "Table 2 Improved living SPL": "printed '55' (read 5.5)",
    "Table 2 Improved avg SR": "printed '17325' (read 17.3)",
    "Table 4 GLA3C Table SR": "printed '83' (read 8.3)",
}
