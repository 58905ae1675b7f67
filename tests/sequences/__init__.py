"""Tests of dmdbench.sequences (the sequences/ folder)."""
