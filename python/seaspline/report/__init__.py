"""Figures (PNG) and the self-contained HTML report of result folders."""
