"""Benchmark programs: each prints median, p99 and the ratio to a baseline measured in the same
run, on this machine; none asserts anything."""
