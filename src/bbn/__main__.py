"""``python -m bbn``: see `bbn.cli`."""

import sys

from .cli import main

sys.exit(main())
