"""A controller written outside dobdrive to its contract: the paper's digital PD, C(z) = kp + kd (1 - z^-1).

Run it like a built-in::

    dobdrive run --controller scenarios/examples/my_pd.py:MyPD
    dobdrive table2 --controller pd scenarios/examples/my_pd.py:MyPD --host none
    dobdrive run --controller scenarios/examples/my_pd.py:MyPD --controller-option kp=0.3

It reproduces the built-in ``pd`` to rounding (the tests check 1e-9).
"""


class MyPD:
    """u = kp e + kd (e - e_prev) on e = -y, y the lateral deviation at the preview distance."""

    def __init__(self, context, kp: float = 0.2, kd: float = 0.07):
        self.kp = float(kp)  # [rad/m]
        self.kd = float(kd)  # [rad/m]
        self.sample_time_s = context.sample_time_s
        self.reset()

    def reset(self) -> None:
        self.last_error_m = 0.0

    def step(self, m) -> float:
        error_m = m.lateral_reference_m - m.lateral_deviation_m
        command = self.kp * error_m + self.kd * (error_m - self.last_error_m)
        self.last_error_m = error_m
        return command
