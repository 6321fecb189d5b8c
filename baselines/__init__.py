"""Baseline policies, the scorer and the reproduction report of pdilc-gym."""
