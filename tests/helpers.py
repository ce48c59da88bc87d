"""Shared test helpers: the FE reference's argument list from a Wing, and the set-up of
the tests that start monitor processes."""


def fe_args(wing):
    """Keyword arguments of tests/fe_reference.py functions for ``wing``."""
    return dict(m=wing.m, S_y=wing.S_y, I_y=wing.I_y, EI=wing.EI, GJ=wing.GJ, c=wing.c,
                a=wing.a, l1=wing.l1, l2=wing.l2, k=wing.k, psi=wing.psi,
                rho_inf=wing.rho_inf)


def monitor_setup(tmp_path_factory, tag: str):
    """The module set-up of the tests that start monitor processes, as a generator for a
    fixture: the test grid's envelope in a cache, a directory, the ROS environment for
    child processes, rclpy and a :class:`~foldwing_ros.testing.Probe` (``probe_<tag>``)."""
    import rclpy
    from foldwing_core import presets
    from foldwing_ros import envelope as E
    from foldwing_ros.testing import TEST_GRID_PARAMS as P, Probe, ros_environment
    grid = E.Grid(P["envelope.fold_step_deg"], P["envelope.u_max"], P["envelope.speed_step"],
                  P["n_modes"])
    cache = str(tmp_path_factory.getbasetemp() / "envelope_cache")
    E.build_envelope(presets.duke(), "unsteady", grid, workers=2, cache_dir=cache)
    base = tmp_path_factory.mktemp(tag)
    env = ros_environment(str(base / "ros_log"))
    rclpy.init()
    probe = Probe(name=f"probe_{tag}")
    try:
        yield {"cache": cache, "base": base, "env": env, "probe": probe}
    finally:
        probe.feed(None)
        probe.close()
        rclpy.shutdown()
