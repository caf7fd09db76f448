"""``python -m covcomm``: the same as the ``covcomm`` command."""

from covcomm.cli import main

raise SystemExit(main())
