"""``python -m hapsplan`` runs the command-line interface."""

from hapsplan.cli import entry

raise SystemExit(entry())
