"""Entry points behind the CLI: evaluation, benchmarks, the demo (and, later, training and the leaderboard)."""
