"""SUMO networks: the built-in roads built from Python (:mod:`dobdrive.sumo_net.builder`), routes on any network
(:mod:`dobdrive.sumo_net.routes`), OpenDRIVE import and traffic for your own networks (:mod:`dobdrive.sumo_net.imports`)."""
