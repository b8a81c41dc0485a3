"""``python -m arcball_hid`` is the ``arcball-hid`` command."""

import sys

from arcball_hid.cli import main

sys.exit(main())
