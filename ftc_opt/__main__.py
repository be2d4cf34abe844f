"""``python -m ftc_opt``: the ``ftc-opt`` command."""

from .app.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
