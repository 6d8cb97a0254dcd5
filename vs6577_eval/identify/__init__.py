"""`vs6577 identify`: the driver's servo model fitted to a run, joint by joint.

Input is what any run records: joint_command (what the arm was told) and joint_states
(what it did), from this package's bags, the emulator, a real controller or `ros2 bag
record`. Per joint, the servo of vs6577_driver/servo.py away from its limits is a linear
recursion (semi-implicit Euler at the servo period dt):

    y_k = kp dt^2 u_k + (2 - kp dt^2 - kd dt) y_{k-1} - (1 - kd dt) y_{k-2},
    kp = (2 pi f)^2, kd = 2 zeta (2 pi f),

driven by the commands held as the driver holds them (the newest one stamped at least
command_delay_s before the cycle) and seen dead_time_s later. Because that is linear and
time-invariant, a dead time is a shift of the simulated output, so each evaluation of the
output-error cost is one IIR filter pass (scipy's lfilter) and one interpolation: a
paper-length run (440,000 samples per joint) is fitted in seconds.

What is fitted, per joint: natural frequency, damping and dead time (output-error least
squares); the velocity and acceleration limits, where the recorded motion stays below
what the linear loop would have done (the limit engaged: it is the median measured speed
over those samples, which are then left out of the loop fit); encoder resolution (the
readings lie on a grid); measurement noise (from the second differences of the fit
residual, less the quantisation share). Backlash is not fitted: at the speeds of the
experiment its effect is indistinguishable from a change of the dead time.

Uncertainties are one standard error from the fit's Jacobian, scaled for the residual's
autocorrelation (an AR(1) effective sample count), so neighbouring samples are not
counted as independent evidence.

The package, one job a module: ``segment`` (a run on the servo's grid), ``problem`` (one joint's
output-error least squares), ``fit`` (a joint fitted in named steps), ``workers`` (the joints on
forked processes), ``identification`` (the result and the servo it makes), ``report`` (table,
JSON, servo file).
"""

from .fit import JointFit, fit_joint
from .identification import Identification, identify
from .report import as_dict, table, to_yaml
from .segment import IdentifyError, Segment, run_span, segment

__all__ = [
    "Identification",
    "IdentifyError",
    "JointFit",
    "Segment",
    "as_dict",
    "fit_joint",
    "identify",
    "run_span",
    "segment",
    "table",
    "to_yaml",
]
