"""``python -m baselines.evaluation``: the same as ``nlink-eval``."""

from baselines.evaluation.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
