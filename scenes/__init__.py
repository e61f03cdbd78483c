"""Built-in scene files (TOML), installed as ``warp_sphdem.scene_files``."""
