"""Plots and reports (needs the ``plot`` extra: matplotlib)."""
