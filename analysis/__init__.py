"""Report scripts: thin command lines over library code in ``sumo_grid``."""
