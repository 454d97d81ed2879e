"""Benchmarks that print their figures (registry: :mod:`hazestudy.benchmarks.registry`)."""
