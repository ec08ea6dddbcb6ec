"""``python -m sumo_pf.cli``: the same as the ``sumo-pf`` command."""
import sys

try:
    from sumo_pf.cli.app import main
except KeyboardInterrupt:  # Ctrl-C while Python is still importing: no traceback
    sys.stderr.write("sumo-pf: interrupted\n")
    sys.exit(130)

sys.exit(main())
