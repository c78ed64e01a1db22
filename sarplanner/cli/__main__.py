"""``python -m sarplanner.cli``: the same as the ``sarplanner`` command."""

from sarplanner.cli import main

main()
