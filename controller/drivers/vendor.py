"""What the vendor drivers (alp.py, spcm.py) share: loading the vendor's Python package lazily,
and the one error a missing package or library gives.

The package is imported only when a driver is opened, so dmdbench imports without it; a test
puts a fake module in ``sys.modules`` under the vendor's name (tests/fakes_alp.py,
tests/fakes_spcm.py).
"""

from __future__ import annotations

import importlib


class MissingDriverLibrary(OSError):
    """The vendor's Python package, or the native library it loads, is not installed: the
    message names it and how to install it (the CLI prints it as one line, exit status 2)."""


def vendor_module(module: str, *, url: str, package: str, extra: str, native: str):
    """``import module`` (alp4lib's ``ALP4``, Spectrum's ``spcm``), or MissingDriverLibrary
    naming the PyPI ``package``, the dmdbench ``extra`` that installs it, and the vendor's
    ``native`` library it needs in turn."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDriverLibrary(
            f"{url} needs the {package} package ({module} is not importable: {exc.msg}): "
            f"pip install 'dmdbench[{extra}]', and {native}") from None


def missing_native(url: str, native: str, exc: BaseException) -> MissingDriverLibrary:
    """The vendor's package is there but its native library could not be loaded."""
    return MissingDriverLibrary(f"{url}: cannot load {native} ({type(exc).__name__}: {exc}); "
                                "install the vendor's driver, or pass its folder in the URL")
