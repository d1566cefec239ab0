"""Tools of the harness itself: the performance benchmarks and the vehicle validation scenarios."""
