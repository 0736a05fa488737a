"""``python -m gainbench``: the command line of ``gainbench.cli``, exiting with its status."""
import sys

from .cli import main

__all__: list[str] = []

sys.exit(main())
