"""The test suite: tests/<package>/ by what they test, shared helpers here (docs/testing.md)."""
