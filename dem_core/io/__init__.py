"""Files: ridge files, checkpoints, VTK output, atomic writes."""
