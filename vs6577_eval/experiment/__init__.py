"""The experiment `vs6577 experiment` runs: ``settings`` (what a run is given, the overrides
checked before it starts), ``processes`` (the nodes and the emulator, started, watched and
stopped), ``graph`` (what must be up before the trajectory starts), ``run`` (one run, its report
and plots; ``learning_runs``, the runs of `vs6577 learn` over ROS). The runner's own ROS node
is ``vs6577_eval.nodes.watch``."""

from .processes import die_with_parent
from .run import interrupted, learning_runs, run
from .settings import ExperimentError, KilledError, Settings, SettingsError, check_overrides, ros_value

__all__ = [
    "ExperimentError",
    "KilledError",
    "Settings",
    "SettingsError",
    "check_overrides",
    "die_with_parent",
    "interrupted",
    "learning_runs",
    "ros_value",
    "run",
]
