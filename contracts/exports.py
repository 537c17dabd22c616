"""The tidy exports' columns (DESIGN.md "Tidy exports"): the contract between app/, which
writes them, and study/, which reads them; and the measures' names as tables show them."""

from __future__ import annotations

RESPONSE_COLUMNS = [
    "participant", "block", "method", "category", "clip", "view_status", "duration_s",
    "first_stroke_s", "correct_s", "final_goal", "true_goal", "idle_time_s", "time_ratio",
    "trajectory_ratio", "effective", "exclusion_reason",
]
STROKE_COLUMNS = ["participant", "clip", "view", "stroke", "start_s", "end_s", "goal", "n_points"]
LIKERT_COLUMNS = ["participant", "method", "item", "scale", "value"]

#: Table I: item number → scale.
LIKERT_SCALES = {1: "legibility", 2: "legibility", 3: "learnability", 4: "learnability",
                 5: "naturalness", 6: "naturalness"}

#: Table II's measures: objective (per response) and subjective (Likert scales).
OBJECTIVE = {"trajectory_ratio": "Trajectory ratio", "time_ratio": "Time ratio",
             "idle_time_s": "User idle time"}
SUBJECTIVE = {"legibility": "Legibility", "learnability": "Learnability",
              "naturalness": "Naturalness"}
MEASURE_LABELS = {**OBJECTIVE, **SUBJECTIVE}
