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
#: One row per stroke point: a guess can be re-resolved by anyone from these.
POINT_COLUMNS = ["participant", "clip", "view", "stroke", "point", "x_px", "y_px",
                 "video_time_s", "motion_time_s", "wall_clock_ms"]
#: One row per participant: their session and their demographics answers.
PARTICIPANT_COLUMNS = [
    "participant", "latin_square_row", "status", "started_at", "ended_at", "session_s",
    "views_completed", "views_interrupted", "views_too_fast",
    "age_band", "gender", "familiarity", "prior_studies", "screen", "viewport", "pointer",
]

#: Table I: item number → scale.
LIKERT_SCALES = {1: "legibility", 2: "legibility", 3: "learnability", 4: "learnability",
                 5: "naturalness", 6: "naturalness"}

#: Table II's measures: objective (per response) and subjective (Likert scales).
OBJECTIVE = {"trajectory_ratio": "Trajectory ratio", "time_ratio": "Time ratio",
             "idle_time_s": "User idle time"}
SUBJECTIVE = {"legibility": "Legibility", "learnability": "Learnability",
              "naturalness": "Naturalness"}
MEASURE_LABELS = {**OBJECTIVE, **SUBJECTIVE}
