"""Master side: sliding mode impedance controller, virtual operator, device world, station process."""
