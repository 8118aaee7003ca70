"""Public path of the physics validation (a contract: external checks call
``gqjax.validate.simulate``).  The code lives in :mod:`gqjax.sim.validate`."""

from gqjax.sim.validate import *  # noqa: F401,F403
from gqjax.sim.validate import __all__  # noqa: F401
