"""``python -m pipelines`` runs the ``lsdem`` command."""

from .cli import main

main()
