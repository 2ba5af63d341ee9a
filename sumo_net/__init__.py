"""SUMO network builder (the pinned ellipse, routes, crosswind polygons, .sumocfg).

The builder is added with the SUMO host (issue 3); this package is installed now so
the layout is fixed.
"""
