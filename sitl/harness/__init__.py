"""In-process experiments: paper cases, metrics, reports, the JSBSim cross-check, benchmarks."""
