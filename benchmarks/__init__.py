"""Benchmark suite of mjx_quad (not part of the installed package): see benchmarks/README.md."""
