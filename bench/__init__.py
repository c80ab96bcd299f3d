"""Benchmarks: each script measures one part and writes its own section of bench/RESULTS.md."""
