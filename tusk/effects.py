"""The undeclared-effect families, named once.

What the virtual tunnel can add to a campaign (``tusk.tunnel.config``, a section each) is what
the residual diagnosis tests for (``tusk.residuals.candidates``, a module each) and what its
studies inject: the same seven names everywhere, in this order (the diagnosis's).
"""

MEASUREMENT_DELAY = "measurement-delay"  # a clock offset between the wrench and the pressures
ACTUATOR_DYNAMICS = "actuator-dynamics"  # servo delay, lag, rate limit, backlash
SENSOR_DYNAMICS = "sensor-dynamics"  # pneumatic tubing lag of the probes and taps
CONTROL_NONLINEARITY = "control-nonlinearity"  # the wrench not affine in the deflections
UNUSED_CHANNEL = "unused-channel"  # a logged column the model does not read
PERIODIC = "periodic"  # a periodic disturbance (motor, shedding)
DRIFT = "drift"  # a slow drift of the balance zero

EFFECT_FAMILIES = (
    MEASUREMENT_DELAY,
    ACTUATOR_DYNAMICS,
    SENSOR_DYNAMICS,
    CONTROL_NONLINEARITY,
    UNUSED_CHANNEL,
    PERIODIC,
    DRIFT,
)


def config_section(family: str) -> str:
    """The tunnel config section of an effect family (``actuator-dynamics`` ->
    ``actuator_dynamics``)."""
    return family.replace("-", "_")
