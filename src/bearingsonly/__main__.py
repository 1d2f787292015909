"""``python -m bearingsonly``: the command line (:mod:`bearingsonly.cli`)."""

from bearingsonly.cli import main

# The guard matters: worker processes of the campaign pool import the main module.
if __name__ == "__main__":
    raise SystemExit(main())
