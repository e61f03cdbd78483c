"""Scene files: the schema of every key (``schema``), parsing and range checks (``config``), built-in
scenes and presets (``loading``), and the particle placement of the regions (``builder``)."""
