"""Output files: atomic writes, probe CSV, run summary, VTK snapshots, checkpoints."""
