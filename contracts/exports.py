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
                  *STROKE_DISPLAY_COLUMNS, "server_lag_s", "clock"]
LIKERT_COLUMNS = ["participant", "method", "item", "scale", "value"]
#: One row per stroke point: a guess can be re-resolved by anyone from these.
POINT_COLUMNS = ["participant", "clip", "view", "stroke", "point", "x_px", "y_px",
                 "video_time_s", "motion_time_s", "wall_clock_ms"]
#: One row per participant: their session and their demographics answers.
PARTICIPANT_COLUMNS = [
    "participant", "latin_square_row", "status", "outcome", "started_at", "ended_at",
    "session_s",
    "views_completed", "views_interrupted", "views_too_fast", "views_failed", "views_replayed",
    "simulated",
    "age_band", "gender", "familiarity", "prior_studies", "screen", "viewport", "pointer",
    "video_display",
]

#: One row per answer to an attention check (the study's attention_checks).
ATTENTION_COLUMNS = ["participant", "block", "check", "instructed", "answer", "passed"]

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

#: submissions.csv: each participant's recruitment ID with their outcome, for the
#: platform's bulk approval (a download of its own, not in the analysis ZIP: it holds the
#: platform's IDs, which the tidy files never do).
SUBMISSION_COLUMNS = ["recruitment_id", "participant", "outcome"]

#: The tidy files by name, and each column's meaning (written as codebook.json beside
#: every export): declared with the columns, so a new column gets its entry here too.
KINDS = {"responses": RESPONSE_COLUMNS, "strokes": STROKE_COLUMNS, "likert": LIKERT_COLUMNS,
         "points": POINT_COLUMNS, "participants": PARTICIPANT_COLUMNS,
         "attention": ATTENTION_COLUMNS}

CODEBOOK = {
    "responses": {
        "participant": "pseudonymous participant code (P + database number)",
        "block": "block number in the participant's order (1 = first method shown)",
        "method": "planner that produced the clip (fastapp, effdist, trajdist, ...)",
        "category": "same_side, different_side or middle (scenario category)",
        "clip": "clip id in the clip set's manifest",
        "view_status": "completed, or interrupted (the session ended on it, or a reload cut "
                       "it off and moved on, as sessions of earlier versions did)",
        "duration_s": "D: seconds from motion start to arrival (motion time: 0 = the robot "
                      "starts moving)",
        "first_stroke_s": "start of the first stroke, seconds of motion time",
        "correct_s": "t_c: end of the stroke after which every guess names the true goal, "
                     "seconds of motion time (blank when the final guess is wrong or missing)",
        "final_goal": "goal index of the last stroke (blank: no guess)",
        "true_goal": "goal index the robot reached (goals are numbered left to right)",
        "idle_time_s": "idle time = first_stroke_s, seconds of motion time",
        "time_ratio": "min(t_c, D) / D (both in motion time)",
        "trajectory_ratio": "1 - L(min(t_c, D)) / L(D), L the cumulative path length",
        "effective": "true for a completed view with a correct final guess",
        "exclusion_reason": "why a response is not effective: failed_attention (the participant "
                            "failed the study's attention checks by its attention_rule; their "
                            "Likert answers are left out too), interrupted, unwatched "
                            "(completed sooner after its video began to play than the clip "
                            "runs, fast_completion = flag, or passed over because its video "
                            "could not be shown, see participants' views_failed), replayed "
                            "(a reload cut the clip off and it was shown again: the guess "
                            "saw part of it twice), "
                            "backdated (a stroke's claimed times do not fit the server's "
                            "clock, see strokes' clock), no_guess, incorrect. A block whose "
                            "clip was interrupted or unwatched leaves its Likert answers out",
    },
    "strokes": {
        "participant": "pseudonymous participant code",
        "clip": "clip id",
        "view": "position of the view in the participant's session",
        "stroke": "stroke number within the view (1 = first, in order of its end time)",
        "start_s": "motion time of the stroke's first point: its video time minus the "
                   "clip's motion_start_s",
        "end_s": "motion time of the stroke's last point (its guess time); the participant "
                 "page and timeline show video time = end_s + motion_start_s",
        "goal": "goal the server resolved the stroke to (enclosed, else nearest centroid)",
        "n_points": "number of recorded points",
        "display_w_px": "width of the video on the participant's screen as they drew, CSS px "
                        "(blank for strokes stored before it was recorded)",
        "display_h_px": "height of the video on the participant's screen as they drew, CSS px",
        "server_lag_s": "seconds by which the stroke's claimed video time (its last point's) "
                        "trails where the video was by the server's clock when the stroke "
                        "arrived (since its video began to play, as the page reported it "
                        "within clock_startup_s of the video's first request, else since "
                        "that request; the trip included; blank: no video request before "
                        "it, or a simulated participant)",
        "clock": "what the server's clock says of the stroke's times (blank: they fit): "
                 "unplayed (before any of the video was served), backdated (its last video "
                 "time trails the video by more than the study's clock_tolerance_s), ahead "
                 "(a time the video had not reached), span (its video-time span differs "
                 "from its wall-clock span); its view is then backdated",
    },
    "likert": {
        "participant": "pseudonymous participant code",
        "method": "method of the block the answers follow",
        "item": "questionnaire item number, 1 to the study's number of likert_items (the "
                "paper's Table I by default: 1-6)",
        "scale": "the Table II scale the item counts towards, from the study's likert_scales "
                 "(Table I: legibility 1-2, learnability 3-4, naturalness 5-6)",
        "value": "answer on the study's 1 to likert_points scale (default 1-5)",
    },
    "points": {
        "participant": "pseudonymous participant code",
        "clip": "clip id",
        "view": "position of the view in the participant's session",
        "stroke": "stroke number within the view (as in strokes.csv)",
        "point": "point number within the stroke (1 = first)",
        "x_px": "x in video pixels (origin top-left, x right; the manifest's coordinates)",
        "y_px": "y in video pixels (y down)",
        "video_time_s": "video time of the point, seconds from the video's start",
        "motion_time_s": "motion time of the point: video_time_s minus the clip's "
                         "motion_start_s (the time base of strokes.csv and responses.csv)",
        "wall_clock_ms": "the participant's clock, ms since 1970 (UTC)",
    },
    "participants": {
        "participant": "pseudonymous participant code",
        "latin_square_row": "row of the balanced Latin square (0-based; the method order); "
                            "blank until the first study clip",
        "status": "consented, in_progress or completed",
        "outcome": "completed, failed_attention (finished, but failed the study's attention "
                   "checks by its attention_rule), in_progress, dropped (idle past the "
                   "study's dropout_minutes), interrupted (reloads cut clips off more often "
                   "than the study's max_interruptions) or duplicate_id (a second session "
                   "under a recruitment ID, begun without the first one's secret_params)",
        "started_at": "consent time, ISO 8601 UTC (server clock)",
        "ended_at": "completion time, ISO 8601 UTC (server clock; blank: not finished)",
        "session_s": "ended_at minus started_at, seconds (server clock; blank: not finished)",
        "views_completed": "study clips completed",
        "views_interrupted": "study clips the session ended on (or, in earlier versions, "
                             "that a reload cut off)",
        "views_too_fast": "study clips completed sooner than they run (fast_completion = flag)",
        "views_failed": "study clips passed over because their video could not be shown "
                        "(the file missing on the server, or the browser unable to play it)",
        "views_replayed": "study clips shown again from the start after a reload",
        "simulated": "true for a bot of `legible simulate` (its clock is its own)",
        "age_band": "demographics: age band",
        "gender": "demographics: gender",
        "familiarity": "demographics: familiarity with robots, 1-5",
        "prior_studies": "demographics: took part in robotics studies before (true/false)",
        "screen": "device: screen size, CSS px (WIDTHxHEIGHT), as the browser reported it",
        "viewport": "device: browser window size at the demographics page, CSS px",
        "pointer": "device: primary pointer, fine (mouse, pen) or coarse (touch)",
        "video_display": "device: the video's size on screen (CSS px, WIDTHxHEIGHT) that most "
                         "of their strokes were drawn at (blank: no stroke recorded it)",
    },
    "submissions": {
        "recruitment_id": "the study's identity parameter (identity_param, e.g. PROLIFIC_PID) "
                          "as the link gave it, trimmed and, where case-insensitive, "
                          "case-folded; blank for a plain link",
        "participant": "pseudonymous participant code (as in the tidy files)",
        "outcome": "completed, failed_attention, in_progress or dropped (as in "
                   "participants.csv)",
    },
    "attention": {
        "participant": "pseudonymous participant code",
        "block": "the block whose questionnaire held the check",
        "check": "the check's number in the study's attention_checks (1 = first)",
        "instructed": "the answer the check's text asked for",
        "answer": "the answer given",
        "passed": "true when the answer is the instructed one",
    },
    "notes": "UTF-8, header row; times in seconds of motion time (video time minus the "
             "clip's motion_start_s) unless a column says video time. Practice views and "
             "pilot sessions are not included.",
}
