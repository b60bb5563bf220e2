"""``python -m sdftrack.cli``: the ``sdftrack`` command."""

from sdftrack.cli import main

main()
