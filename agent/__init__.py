"""dobdrive's ego agent and its one closed loop.

- vehicle: parameter sets (:mod:`dobdrive.agent.params`), the single-track model as pure
  functions (:mod:`dobdrive.agent.model`), discretisation (:mod:`dobdrive.agent.discretize`), the
  plants (:mod:`dobdrive.agent.plants`);
- controllers: the contract, the registry and the built-ins (:mod:`dobdrive.agent.controllers`);
- the road and the crosswind (:mod:`dobdrive.agent.road`, :mod:`dobdrive.agent.geometry`), CAN delays
  (:mod:`dobdrive.agent.delay`, :mod:`dobdrive.agent.filters`), the ACC (:mod:`dobdrive.agent.longitudinal`);
- the engine (:mod:`dobdrive.agent.engine`) and its hosts: none, or SUMO
  (:mod:`dobdrive.agent.sumo_host`, over :mod:`dobdrive.agent.sumo_adapter`, the only module that talks to SUMO);
- the batched sweep path (:mod:`dobdrive.agent.batch`) and the parameter-space design (:mod:`dobdrive.agent.design`).

Nothing in this package reads files or the working directory at import time.
"""
