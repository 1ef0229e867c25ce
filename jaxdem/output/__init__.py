"""What a run writes and reads back: JSON and versions, trajectories (extxyz, VTK),
checkpoints, animations, geometry plots and the progress bar."""
