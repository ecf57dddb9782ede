"""flightsim: cooperative UAV target tracking and collision avoidance studies on JSBSim.

The package follows the block diagram of Prevost et al. (2008): ``flight`` (JSBSim
vehicles under autopilot), ``identification``, ``estimation``, ``planning``,
``mission`` and ``study``, over the shared ``io`` (strict readers), ``geometry`` and ``resources``; ``cli`` on top.
"""

__version__ = "0.1.0"


def _numba_cache_dir() -> None:
    # numba caches compiled kernels beside their source by default: inside site-packages for an
    # installed wheel (often read-only, and shared by every user). The user's cache folder instead,
    # unless the user chose one; set before numba is first imported, which reads it once.
    import os

    if "NUMBA_CACHE_DIR" not in os.environ:
        from platformdirs import user_cache_dir

        os.environ["NUMBA_CACHE_DIR"] = os.path.join(user_cache_dir("flightsim"), "numba")


_numba_cache_dir()
