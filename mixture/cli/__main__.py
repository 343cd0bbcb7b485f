"""``python -m mixture.cli`` runs the ``mixture`` command."""

import sys

from mixture.cli import main

sys.exit(main())
