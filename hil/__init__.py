"""Core of the teleoperation HIL emulator: plant models, drive physics, wire format, loop, metrics."""
