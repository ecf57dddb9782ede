"""Estimation: the EKF of paper section 2.1 and the trajectory prediction of section 2.2.

``noise`` holds the covariances ``W_nl``, ``W_l`` and ``V`` of an object class,
``motion`` the state equation (13) and its linearization (14), ``ekf`` one filter
(filterpy at the core, with gating and fusion), ``prediction`` eqs. (16)-(20), and
``track`` the life of a track: initialization, missed samples, dropping.
"""
