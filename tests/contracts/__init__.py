"""Tests of dmdbench.contracts (the contracts/ folder)."""
