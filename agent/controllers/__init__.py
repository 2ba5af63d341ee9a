"""Controllers: the contract (:mod:`dobdrive.agent.controllers.contract`), the one door they come through
(:mod:`dobdrive.agent.controllers.registry`), and the built-ins: the paper's PD, DOB and CDOB
(:mod:`dobdrive.agent.controllers.paper`), dobdrive's delay-identifying preview DOB (:mod:`dobdrive.agent.controllers.pdob`),
the Smith predictor (:mod:`dobdrive.agent.controllers.smith`) and the field's baselines Stanley and LQR
(:mod:`dobdrive.agent.controllers.baselines`). The observers' nominal models and filters are in
:mod:`dobdrive.agent.controllers.observer_models`; ``lqr+actuator`` (:mod:`dobdrive.agent.controllers.actuated`)
has its models and gains in :mod:`~dobdrive.agent.controllers.actuated_models` and its identification in
:mod:`~dobdrive.agent.controllers.actuated_identification`.
"""
