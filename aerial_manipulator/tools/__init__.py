"""Command-line tools: main job, scenario reproduction, figures, design maps, benchmarks."""
