"""``python -m safecli.cli``: the same command line as ``safecli``."""

from safecli.cli import main

main()
