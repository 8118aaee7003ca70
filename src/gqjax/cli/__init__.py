"""The ``gqjax`` command line (:mod:`gqjax.cli.app`)."""

from gqjax.cli.app import main

__all__ = ["main"]
