"""Reporting: from results records to numbers with their intervals (stats, aggregate), tables and
figures (leaderboard, figures). It imports `eval.results`, the task list and `common` only."""
