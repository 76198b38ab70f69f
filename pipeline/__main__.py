"""``python -m pipeline`` is the ``adhesion`` command."""

import sys

from pipeline.cli import main

sys.exit(main())
