"""The tidy exports' columns (docs/architecture.md, "Contracts"): the contract between app/, which
writes them, and study/, which reads them; and the measures' names as tables show them."""

from __future__ import annotations

RESPONSE_COLUMNS = [
    "participant", "block", "method", "category", "clip", "view_status", "duration_s",
    "first_stroke_s", "correct_s", "final_goal", "true_goal", "idle_time_s", "time_ratio",
    "trajectory_ratio", "effective", "exclusion_reason",
]
#: The video's size on screen at each stroke; exports before it was recorded lack them.
STROKE_DISPLAY_COLUMNS = ["display_w_px", "display_h_px"]
STROKE_COLUMNS = ["participant", "clip", "view", "stroke", "start_s", "end_s", "goal", "n_points",
                  *STROKE_DISPLAY_COLUMNS, "server_lag_s"]
LIKERT_COLUMNS = ["participant", "method", "item", "scale", "value"]
#: One row per stroke point: a guess can be re-resolved by anyone from these.
POINT_COLUMNS = ["participant", "clip", "view", "stroke", "point", "x_px", "y_px",
                 "video_time_s", "motion_time_s", "wall_clock_ms"]
#: One row per participant: their session and their demographics answers.
PARTICIPANT_COLUMNS = [
    "participant", "latin_square_row", "status", "started_at", "ended_at", "session_s",
    "views_completed", "views_interrupted", "views_too_fast",
    "age_band", "gender", "familiarity", "prior_studies", "screen", "viewport", "pointer",
    "video_display",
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
#: What each measure counts in, with its time base where it has one: the participant page
#: shows video time, the exports and tables motion time (video time − motion_start_s).
MEASURE_UNITS = {"trajectory_ratio": "share of the path, 0-1",
                 "time_ratio": "share of the motion time, 0-1",
                 "idle_time_s": "s of motion time",
                 **{scale: "mean of its items, 1-5" for scale in SUBJECTIVE}}
