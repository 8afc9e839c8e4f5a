"""The `teleop` command: offline engine, demo, sweeps, reports."""
