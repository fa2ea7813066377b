"""``python -m cmmsd``: the same command line as ``cmmsd``."""

from .cli import main

raise SystemExit(main())
