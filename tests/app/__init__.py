"""Tests of the application layer: dmdbench/ itself (cli, workflows, api, figures, results, ...)."""
