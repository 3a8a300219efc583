"""Input delay: the plant acts on the input a time ``tau_delay`` after it was recorded.

Physics
-------
Computation, communication (USB / serial) and amplifier latency delay the
input: ``u_eff(t) = u(t - tau_delay)``.  The delay is continuous, estimated
in seconds, not only in whole samples.

Smooth form
-----------
The model's ODE is unchanged: the effect sets
:attr:`PlantModel.input_delay` to the parameter's name, and every simulator
applies the one discrete-time definition of :mod:`pendid.delay`: over each
sample interval the mean of the delayed held input, which on a uniform grid
interpolates linearly between samples,
``u_d[k] = sum_j max(0, 1 - |tau_delay / dt - j|) u[k - j]``.  That is
piecewise linear in ``tau_delay``, hence differentiable except at whole
multiples of ``dt`` (where the derivative from the right is taken), which is
enough for Gauss-Newton; an exact delay of a zero-order-hold signal would
shift a step within a sample and have an impulsive Jacobian (the virtual lab
applies it exactly, integrating finer than a sample).  The first input is
held before the run starts.  All inputs share the one delay.

The simulator sizes its buffer from the parameter's *upper bound*
(``0.1`` s): a delay beyond it holds the oldest kept input.

Neutral value ``tau_delay = 0``: the weights are ``1`` on ``u[k]`` and ``0``
on every shifted copy, so ``u_d = u`` exactly.
"""

from __future__ import annotations

from pendid.effects.base import SOURCE, Effect, Extension
from pendid.errors import ConfigError
from pendid.models.base import Parameter, PlantModel

__all__ = ["InputDelay"]

MAX_DELAY = 0.1
"""Upper bound of ``tau_delay`` in s (and the simulator's delay buffer)."""


class InputDelay(Effect):
    """``input_delay``: adds ``tau_delay`` (s, neutral 0), applied by the simulator to every input."""

    kind = "input_delay"
    target_type = None
    sentence = (
        "The plant receives each input tau_delay seconds after it was recorded, because of computation, "
        "communication or amplifier latency, so the whole response is shifted later in time."
    )
    smooth_form = "u_d[k] = sum_j max(0, 1 - |tau_delay/dt - j|) u[k - j] (linear interpolation between samples)"

    def parameter_names(self, target):
        return ("tau_delay",)

    def parameters(self, model: PlantModel, target):
        return (
            Parameter("tau_delay", 0.0, 0.0, MAX_DELAY, "s", SOURCE, "input delay (continuous, in seconds)"),
        )

    def apply(self, model: PlantModel, target) -> PlantModel:
        if model.input_delay is not None:
            raise ConfigError(
                f"extensions: input_delay: model {model.name} already has an input delay ({model.input_delay})"
            )
        ext = Extension(model, self.parameters(model, target))
        return ext.build(self.full_name(target), input_delay="tau_delay")
