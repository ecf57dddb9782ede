"""flightsim: cooperative UAV target tracking and collision avoidance studies on JSBSim.

The package follows the block diagram of Prevost et al. (2008): ``flight`` (JSBSim
vehicles under autopilot), ``identification``, ``estimation``, ``planning``,
``mission``, ``geometry``, ``io`` and ``cli``.
"""

__version__ = "0.1.0"
