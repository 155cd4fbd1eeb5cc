"""Benchmarks behind ``cdc-sil bench NAME``."""
