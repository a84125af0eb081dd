"""Policies, training and benchmarks built on voroflock_env's public API."""
