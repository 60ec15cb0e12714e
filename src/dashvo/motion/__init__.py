"""Relative camera motion from the essential matrix, chosen by driving heuristics."""
