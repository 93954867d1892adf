"""Training algorithms. Each owns its loop and writes a run directory."""
