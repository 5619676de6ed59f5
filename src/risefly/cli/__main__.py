"""``python -m risefly.cli``: the ``risefly`` command."""

from risefly.cli import main

raise SystemExit(main())
