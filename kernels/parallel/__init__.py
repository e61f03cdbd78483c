"""Device code of the multi-rank drivers (``warp_sphdem.parallel``)."""
