"""``python -m hapsplan`` runs the command-line interface."""

from hapsplan.cli import main

raise SystemExit(main())
