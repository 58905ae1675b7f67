"""``python -m dmdbench.cli ...``: the same as the ``dmdbench`` script."""

import sys

from dmdbench.cli import main

sys.exit(main())
