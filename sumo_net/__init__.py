"""SUMO networks: the built-in roads built from Python (:mod:`sumo_net.builder`), routes on any network
(:mod:`sumo_net.routes`), OpenDRIVE import and traffic for your own networks (:mod:`sumo_net.imports`)."""
