"""Slave side: terminal sliding mode controller, environment world, station process."""
