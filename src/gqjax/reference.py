"""Public path of the exact CPU reference (a contract: external checks call
``gqjax.reference.pqh_gws`` and friends).  The code lives in
:mod:`gqjax.baselines.reference`."""

from gqjax.baselines.reference import *  # noqa: F401,F403
from gqjax.baselines.reference import __all__  # noqa: F401
