"""The front door's functions (``dmdbench.api``, exported by ``import dmdbench``) document
themselves in numpydoc form (issue 29, item 4).

What it expects: each function ``dmdbench`` exports from dmdbench.api has a Parameters
section naming every parameter of its signature and nothing else, a Returns section with a
type and its words, and a Raises section naming exceptions that exist (where it raises on bad
input: every one but selftest, which reports a failed check instead)."""

from __future__ import annotations

import builtins
import inspect

import pytest

import dmdbench
from dmdbench import api

docscrape = pytest.importorskip("numpydoc.docscrape")

FUNCTIONS = [name for name in dmdbench.__all__
             if getattr(api, name, None) is not None and inspect.isfunction(getattr(api, name))]
NO_RAISES = {"selftest"}  # a spec that cannot be opened is a failed check, not an exception


def _doc(name):
    return docscrape.FunctionDoc(getattr(api, name))


def _known_exception(name: str) -> bool:
    """A builtin exception, or one of the project's by its class name."""
    if isinstance(getattr(builtins, name, None), type):
        return issubclass(getattr(builtins, name), BaseException)
    from dmdbench.bench.config import ConfigError
    from dmdbench.contracts.ports import HardwareError
    from dmdbench.controller.run_file import RunFileError
    from dmdbench.sequences.fields import SceneError
    from dmdbench.sequences.sequence_file import SequenceFileError, UnknownPresetError

    from dmdbench.workflows.sweep import SweepSpecError

    known = (ConfigError, HardwareError, RunFileError, SceneError, SequenceFileError,
             UnknownPresetError, SweepSpecError)
    return name in {cls.__name__ for cls in known}


def test_the_front_door_exports_its_ten_functions():
    assert FUNCTIONS == ["load_sequence", "write_sequence", "run", "compare", "tradeoff",
                         "sweep", "read_run", "open_hardware", "selftest", "plan"]


@pytest.mark.parametrize("name", FUNCTIONS)
def test_parameters_name_the_signature(name):
    documented = [p for entry in _doc(name)["Parameters"]
                  for p in entry.name.replace(" ", "").split(",")]
    assert documented == list(inspect.signature(getattr(api, name)).parameters), name


@pytest.mark.parametrize("name", FUNCTIONS)
def test_returns_say_what_comes_back(name):
    returns = _doc(name)["Returns"]
    assert len(returns) == 1 and returns[0].type and " ".join(returns[0].desc).strip(), name


@pytest.mark.parametrize("name", FUNCTIONS)
def test_raises_name_real_exceptions(name):
    raises = [e.strip() for entry in _doc(name)["Raises"]
              for e in (entry.type or entry.name).split(",")]
    if name in NO_RAISES:
        assert raises == []
        return
    assert raises, f"{name}: no Raises section"
    assert all(_known_exception(e) for e in raises), (name, raises)
