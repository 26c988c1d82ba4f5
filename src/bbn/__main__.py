"""``python -m bbn``: see `bbn.cli`."""

import sys

try:
    from .cli import main
except KeyboardInterrupt:  # Ctrl-C while the package loads
    print("bbn: interrupted (no partial file was written)", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
