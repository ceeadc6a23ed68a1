"""The launch-free process harness the tests, benchmarks and programs share: start executables,
wait for the graph, fly a lockstep run, test hosts in network namespaces."""
