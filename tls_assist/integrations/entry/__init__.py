"""Files handed to the CARLA leaderboard as ``--agent``; each only imports the real code (see RUNBOOK.md)."""
