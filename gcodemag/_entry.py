"""The ``gcodemag`` console script.

Importing the CLI loads click and, through the commands, numpy, shapely and the rest, which takes a
noticeable moment; a Ctrl-C in that moment would end in a KeyboardInterrupt traceback. The package
root is lazy, so importing this module costs next to nothing, and an interrupt during the CLI's own
imports ends here with one line and exit code 130.
"""

import sys


def main():
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("gcodemag: interrupted\n")
        sys.exit(130)  # cli.exitcodes.INTERRUPTED, which cannot be imported without the CLI
    return cli_main()


if __name__ == "__main__":  # pragma: no cover
    main()
