"""Monte Carlo fault campaigns: spec files, seeded sampling, one run per condition on the
torque or rates path (in process, or over MAVLink), executors, statistics and figures."""
