"""Writers: a :class:`~sumo_pf.data.tracks.Tracks` table in a real data set's file layout
(NGSIM's 18 columns in feet, highD's three CSVs), so that the readers in
:mod:`sumo_pf.data.readers` read it back. Used by ``sumo-pf synth`` to make recordings with
known drivers; each writer takes the table and a target path and writes nothing else."""
