"""Particle filter over IDM parameters: model (``model``), weights, resampling, the
algorithm (``filter``), observations from Tracks or arrays, and ``estimate`` (the drivers
table). See DESIGN.md."""
