"""What runs the library rather than being it: the command line, the synthetic cohorts and the benchmarks."""
