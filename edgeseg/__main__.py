"""``python -m edgeseg`` is the same as the ``edgeseg`` console script."""

from edgeseg.cli.main import main

if __name__ == "__main__":
    raise SystemExit(main())
