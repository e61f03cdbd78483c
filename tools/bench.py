"""The benchmark command from a source checkout: ``python tools/bench.py [options]`` is
``warp-sphdem bench [options]`` (the package ``warp_sphdem.bench``; ``--help`` lists the options)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, not an installed one

from warp_sphdem.bench.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
