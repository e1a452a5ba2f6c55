"""``python -m icemelt`` runs the command line (:func:`icemelt.cli.main`)."""
from icemelt.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
