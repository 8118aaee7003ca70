"""Deprecated alias of :mod:`gqjax.engine`'s public types (kept for old imports)."""

from gqjax.engine import Config, Quality, Solution, Status  # noqa: F401
