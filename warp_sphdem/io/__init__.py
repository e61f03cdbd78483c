"""Run outputs: frames (``frames``, HDF5), checkpoints (``checkpoint``), USD stages (``usd``) and
quick-look PNGs (``render``)."""
