"""Questions answered with many runs: robustness sweeps and the benchmark (floor 6)."""
