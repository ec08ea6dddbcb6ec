"""Estimating drivers from data: the particle filter (``pf``, configured by ``config``) and
the offline least-squares calibration (``calibration``)."""
