"""Tests of dmdbench.controller (the controller/ folder)."""
