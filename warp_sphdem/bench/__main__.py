"""``python -m warp_sphdem.bench [options]``: ``warp-sphdem bench``, ``--merge A B -o OUT``, ``--target``."""

import sys

from warp_sphdem.bench.cli import main

if __name__ == "__main__":
    sys.exit(main())
