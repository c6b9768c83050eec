"""Analysis of collected results: Boyer et al.'s rheology (boyer.py) and its fit to a
campaign (fit.py), shared by the collection (steady.nc keeps the fit) and the report."""
