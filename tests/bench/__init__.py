"""Tests of dmdbench.bench (the bench/ folder)."""
