"""Latency injection between the stations: delay models, timed release, proxy, playout, tc helper."""
