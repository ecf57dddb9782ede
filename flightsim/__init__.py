"""flightsim: cooperative UAV target tracking and collision avoidance studies on JSBSim.

The package follows the block diagram of Prevost et al. (2008): ``flight`` (JSBSim
vehicles under autopilot), ``identification``, ``estimation``, ``planning``,
``mission`` and ``study``, over the shared ``io`` (strict readers), ``geometry`` and ``resources``; ``cli`` on top.
"""

__version__ = "0.1.0"
