"""The one place where SI quantities meet JSBSim's feet, slugs and pounds.

Everything in flightsim is SI with angles in radians; only the code that reads or
writes JSBSim properties converts, and it does so through these constants.
"""

M_PER_FT = 0.3048
FT_PER_M = 1.0 / M_PER_FT
N_PER_LBF = 4.4482216152605
M_PER_S_PER_KT = 1852.0 / 3600.0


def m_to_ft(x_m: float) -> float:
    """Metres (or m/s) to feet (or ft/s)."""
    return x_m * FT_PER_M


def ft_to_m(x_ft: float) -> float:
    """Feet (or ft/s) to metres (or m/s)."""
    return x_ft * M_PER_FT
