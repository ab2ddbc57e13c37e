"""Benchmarks (not tests): ``python -m benches surface``.

Each benchmark times seaspline and a peer in the same process and prints medians and ratios.
"""
