"""lumenforce batch: a study's trials re-analysed on Dask, with a study report."""
