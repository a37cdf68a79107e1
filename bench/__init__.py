"""Benchmarks (not tests): they report what they measured, beside a baseline from the same run."""
