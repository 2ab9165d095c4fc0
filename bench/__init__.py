"""gyrolab's benchmarks: `make bench` runs every module's main() in one process."""
