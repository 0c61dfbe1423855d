"""Experiments, benchmarks and campaigns (`asv-autonomy bench ...`)."""
