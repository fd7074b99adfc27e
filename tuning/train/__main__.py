"""``python -m tuning.train``: the ``follow-train`` command."""

from tuning.train.run import main

raise SystemExit(main())
