"""Every list of choices, written once: the scenario schema, the controllers and the command line read them here.

A module of plain tuples with no imports, so the command line builds its parser
from it without importing numpy (``dobdrive --help`` answers at once).
"""

__all__ = ["PD_FORMS", "NOMINAL_MODELS", "DISCRETIZATIONS", "DELAY_PROFILES", "BUILTIN_ROADS", "PATH_KINDS",
           "START_MODES", "HOSTS", "PLANTS", "BUILT_PLANTS", "LONGITUDINAL_MODELS",
           "WEIGHT_METHODS", "BATCH_MODES", "BENCH_PARTS"]

PD_FORMS = ("backward", "backward-ts")  # the paper's PD, eq. (9): backward difference, and the one with Ts
NOMINAL_MODELS = ("published", "params", "scheduled", "with-actuator")  # the observers' nominal model
DISCRETIZATIONS = ("zoh", "tustin", "backward", "al-alaoui")  # how a filter is discretised
DELAY_PROFILES = ("constant", "random", "triangle")  # the actuator CAN delay over time
BUILTIN_ROADS = ("double-lane-change", "clothoid-highway")  # built by dobdrive.sumo_net beside the ellipse
PATH_KINDS = ("ellipse", "straight", "sumo", *BUILTIN_ROADS)  # [path] kind (or a plug-in: agent.road_plugins)
START_MODES = ("rest", "steady-state")  # [simulation] start
HOSTS = ("none", "sumo")  # [simulation] host
PLANTS = ("auto", "linear", "nonlinear", "commonroad-std")  # [simulation] plant (auto: by the host)
BUILT_PLANTS = PLANTS[1:]  # the plants themselves (--plant on the command line)
LONGITUDINAL_MODELS = ("sumo", "idm")  # the ego's speed in traffic
WEIGHT_METHODS = ("analog", "tustin", "zoh")  # the robust design's weights (dobdrive design --weights)
BATCH_MODES = ("auto", "off")  # a sweep's vectorised core (dobdrive sweep --batch)
BENCH_PARTS = ("startup", "setup", "loop", "batch", "hosted", "stream", "sweep", "soak")  # dobdrive bench --only
