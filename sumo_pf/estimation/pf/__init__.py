"""Particle filter over IDM parameters: the model (``model``), weights, resampling, the
algorithm (``filter``), observations from Tracks or arrays, and ``estimate`` (the drivers
table). Its settings are one :class:`sumo_pf.estimation.config.FilterConfig`. See DESIGN.md."""
