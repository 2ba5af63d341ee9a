"""Controllers: the contract (:mod:`agent.controllers.contract`), the one door they come through
(:mod:`agent.controllers.registry`), and the built-ins: the paper's PD, DOB and CDOB
(:mod:`agent.controllers.paper`), dobdrive's delay-identifying preview DOB (:mod:`agent.controllers.pdob`),
the Smith predictor (:mod:`agent.controllers.smith`) and the field's baselines Stanley and LQR
(:mod:`agent.controllers.baselines`).
"""
