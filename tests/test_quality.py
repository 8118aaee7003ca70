"""Solver settings: Config defaults, validation and the CAPACITY retry sizes."""

import numpy as np
import pytest

import gqjax
from gqjax import defaults


def test_defaults_follow_dtype_and_wrench_set_kind():
    poly = gqjax.Config().resolve(np.float32, exact=False, generators=32)
    assert poly.tol == 0.0 and poly.max_iters == 32
    assert poly.facets == defaults.facet_capacity(32)
    smooth32 = gqjax.Config().resolve(np.float32, exact=True, generators=4)
    smooth64 = gqjax.Config().resolve(np.float64, exact=True, generators=4)
    assert smooth32.tol == defaults.smooth_rtol(np.float32) > smooth64.tol
    assert smooth32.max_iters == defaults.MAX_ITERS_SMOOTH


def test_retry_buffers_never_fall_below_the_derived_default():
    # A user's tiny capacity costs a retry, not a result: the first retry
    # jumps to at least the buffers derived from max_iters.
    cfg = gqjax.Config(capacity=24, horizon=12)
    rc = cfg.resolve(np.float64, exact=False, generators=64)
    grown = cfg.grown(rc, defaults.CAPACITY_GROWTH).resolve(np.float64, exact=False,
                                                            generators=64)
    default = gqjax.Config().resolve(np.float64, exact=False, generators=64)
    assert grown.facets >= default.facets and grown.horizon >= default.horizon
    assert grown.visible >= grown.horizon
    again = cfg.grown(grown, defaults.CAPACITY_GROWTH).resolve(np.float64, exact=False,
                                                               generators=64)
    assert again.facets == defaults.CAPACITY_GROWTH * grown.facets


@pytest.mark.parametrize("kw", [dict(tol=-1.0), dict(tol=float("nan")), dict(max_iters=0),
                                dict(capacity=2.5), dict(max_iters=10_000),
                                dict(retries=-1), dict(retries=1.0)])
def test_bad_settings_raise(kw):
    with pytest.raises(ValueError):
        gqjax.Config(**kw)


def test_retries_default_and_zero():
    assert gqjax.Config().capacity_retries == defaults.CAPACITY_RETRIES
    assert gqjax.Config(retries=0).capacity_retries == 0
    # Not part of the compiled program: the resolved (static) config ignores it.
    rc = [gqjax.Config(retries=r).resolve(np.float64, exact=False, generators=32)
          for r in (0, 5)]
    assert rc[0] == rc[1]
