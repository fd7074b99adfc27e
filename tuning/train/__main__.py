"""``python -m tuning.train``: the ``follow-train`` command."""

from tuning.train.cli import main

raise SystemExit(main())
