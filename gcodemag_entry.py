"""The ``gcodemag`` console script.

It sits outside the package on purpose: importing ``gcodemag`` loads numpy, shapely and the rest,
which takes a noticeable moment, and a Ctrl-C in that moment would otherwise end in a
KeyboardInterrupt traceback. Here it ends with one line and exit code 130.
"""

import sys


def main():
    try:
        from gcodemag.cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("gcodemag: interrupted\n")
        sys.exit(130)
    return cli_main()


if __name__ == "__main__":  # pragma: no cover
    main()
