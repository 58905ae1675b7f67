"""Tests that the documents hold: their commands, the API reference, the notebooks."""
