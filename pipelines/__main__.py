"""``python -m pipelines`` runs the ``lsdem`` command."""

from .cli import main

if __name__ == "__main__":  # worker processes import this module again
    main()
