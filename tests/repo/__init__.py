"""Checks of the repository itself: layers, dead code, signatures, the test collection,
the mutation tooling and the benchmark scripts."""
