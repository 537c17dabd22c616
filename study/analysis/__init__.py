"""The analysis: the paper's measures and statistics (pure functions), the tidy tables,
Tables II–III, the report and its plots, the power planner, statistics across training
seeds, and the machine observers that play a participant watching a clip."""
