"""Input/output: atomic files, checkpoints, USD scenes, pictures."""
