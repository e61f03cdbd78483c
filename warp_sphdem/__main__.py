import sys

from warp_sphdem.cli import main

sys.exit(main())
