"""Physics validation of grasps in MuJoCo / MJX (an application on top of
the metrics): :mod:`gqjax.sim.validate`, public as :mod:`gqjax.validate`."""
