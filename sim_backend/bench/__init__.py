"""Benchmark and evaluation harnesses: the episode runner, audio and direction evals, timings."""
