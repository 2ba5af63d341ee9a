"""dobdrive's ego agent and its one closed loop.

- vehicle: parameter sets (:mod:`agent.params`), the single-track model as pure
  functions (:mod:`agent.model`), discretisation (:mod:`agent.discretize`), the
  plants (:mod:`agent.plants`);
- controllers: the contract, the registry and the built-ins (:mod:`agent.controllers`);
- the road and the crosswind (:mod:`agent.road`, :mod:`agent.geometry`), CAN delays
  (:mod:`agent.delay`, :mod:`agent.filters`), the ACC (:mod:`agent.longitudinal`);
- the engine (:mod:`agent.engine`) and its hosts: none, or SUMO
  (:mod:`agent.sumo_host`, over :mod:`agent.sumo_adapter`, the only module that talks to SUMO);
- the batched sweep path (:mod:`agent.batch`) and the parameter-space design (:mod:`agent.design`).

Nothing in this package reads files or the working directory at import time.
"""
