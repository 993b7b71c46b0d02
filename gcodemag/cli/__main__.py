"""``python -m gcodemag.cli``: the same command as the ``gcodemag`` console script."""

from gcodemag._entry import main

main()
