"""``python -m cmmsd``: the same command line as ``cmmsd``."""

from .cli import main

if __name__ == "__main__":  # imported (by the API reference's autosummary): nothing runs
    raise SystemExit(main())
