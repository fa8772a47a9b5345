"""``python -m dobc`` is the ``dobc`` command."""

import sys

from .cli import main

sys.exit(main())
