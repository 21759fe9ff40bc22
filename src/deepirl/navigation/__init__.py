"""Own maps and demonstrated paths: the goal-conditioned navigation model (SPEC §14, docs/own-data.md)."""
