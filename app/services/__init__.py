"""Business logic of the study server; routes stay thin and call these."""
