"""``python -m train.sweep``: the sweep's command line (:func:`train.sweep.cli.main`)."""

from train.sweep.cli import main

raise SystemExit(main(prog="python -m train.sweep"))
