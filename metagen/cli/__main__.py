"""``python -m metagen.cli``: the same as the ``metagen`` command."""

from . import main

main()
