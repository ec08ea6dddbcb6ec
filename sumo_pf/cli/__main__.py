"""``python -m sumo_pf.cli``: the same as the ``sumo-pf`` command."""
import sys

from sumo_pf.cli.app import main

sys.exit(main())
