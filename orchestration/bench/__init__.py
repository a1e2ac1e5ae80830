"""``ela bench NAME``: benchmarks that print their figures and the ratio to a baseline measured in one run."""
