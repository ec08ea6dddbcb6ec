"""NGSIM readers: one module per layout, all ending in the same normalisation.

* :mod:`.raw` - the original ``trajectories-*.txt``, 18 columns, no header;
* :mod:`.export` - the data.transportation.gov CSV export, 25 columns with ``Location``;
* :mod:`.coifman_li` - the Coifman & Li (2017) I-80 re-extraction, 8 columns.

What they share lives beside them: :mod:`.common` (units, study areas, options),
:mod:`.clock` (repairing a ``Frame_ID`` that is not a shared clock), :mod:`.road` (location,
lane order and lane borders) and :mod:`.normalise` (file units -> Tracks, reused ids,
stated leaders, imputed lengths).

Source: U.S. DOT FHWA, Next Generation Simulation (NGSIM) Vehicle Trajectories. Units in
the files are feet, ft/s, ft/s^2 and ms; ``Local_Y`` is the FRONT centre of the vehicle
along the section, ``Local_X`` its lateral position from the LEFT edge of the section.
"""
