"""`python -m robofish_cosim.cli`: the `robofish` command run as a module."""
import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())
