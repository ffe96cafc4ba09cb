"""``python -m shiptrack``: the ``shiptrack`` command."""

from shiptrack.cli import main

raise SystemExit(main())
