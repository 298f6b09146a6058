"""``python -m stringfold``: the same as the ``stringfold`` command."""
import sys

from stringfold.planner.cli import main

sys.exit(main())
