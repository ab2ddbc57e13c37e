"""Reliability harness (bad input): damaged inputs for every reader and command
line entry point, checked against the outcome rule (:mod:`seaspline.reliability.outcome`).

Run ``python -m seaspline.reliability fuzz --minutes N --out DIR``; docs/reliability.md has
the figures.
"""
