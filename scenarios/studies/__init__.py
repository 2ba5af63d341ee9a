"""The studies: the paper's Table II and figures, the delay and discretisation studies, the real-car
(realism) study and the robust design tool. They use the scenario core and :mod:`dobdrive.scenarios.output`."""
