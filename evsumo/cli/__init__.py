"""The ``evsumo`` command line: one module per command, :mod:`evsumo.cli.main` ties them."""
