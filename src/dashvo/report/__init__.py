"""Plots and the run summary."""
