"""The checks of a ``swingup:`` section against the config's model, plant and runs.

:func:`pendid.nmpc.config.parse_swingup_config` validates the section's schema,
then calls these: every equilibrium, state, input, parameter, output and preset
the section names must exist, and every controller must have its run.  Each
problem is reported through ``fail(key, message)``, one
:class:`~pendid.errors.ConfigError` line naming the file and the key.
"""

from __future__ import annotations

from pathlib import Path

from pendid.errors import ConfigError
from pendid.nmpc.config import CONTROLLER_NAMES, SwingupConfig

__all__ = ["check_model_names", "check_plant", "check_controllers"]


def check_model_names(cfg, sw: SwingupConfig, model, fail) -> None:
    """Equilibria, states, input bounds, scaled parameters and result file the section names exist."""
    states = model.state_names
    for key in ("start", "target"):
        name = getattr(sw, key)
        if name not in model.equilibria:
            fail(key, f"model {model.name} has no equilibrium {name!r} (have: {', '.join(model.equilibria)})")
    for key, names in (
        ("initial_state", sw.initial_state),
        ("angles", sw.angles),
        ("state_bounds", sw.state_bounds),
        ("controller_model.fast_states", sw.controller_model.fast_states),
    ):
        for name in names:
            if name not in states:
                fail(f"{key}.{name}", f"model {model.name} has no state {name!r} (have: {', '.join(states)})")
    if isinstance(sw.input_limit, list) and len(sw.input_limit) != model.nu:
        fail("input_limit", f"expected {model.nu} bounds (inputs {', '.join(model.input_names)}), found {len(sw.input_limit)}")
    for name in sw.controller_model.scale:
        if name not in model.parameter_names:
            fail(f"controller_model.scale.{name}", f"model {model.name} has no parameter {name!r}")
    for name in sw.observer.ekf.augment_parameters:
        if name not in model.parameter_names:
            fail(f"observer.ekf.augment_parameters.{name}", f"model {model.name} has no parameter {name!r}")
    if sw.controller_model.result is not None and not cfg.resolve(sw.controller_model.result).is_file():
        fail("controller_model.result", f"file not found: {sw.controller_model.result}")


def check_plant(cfg, sw: SwingupConfig, fail) -> None:
    """The true plant: its effects, preset, parameters and sensors exist on the config's model."""
    from pendid.config import config_base_model
    from pendid.effects import apply_effects

    base = config_base_model(cfg)
    try:
        plant = apply_effects(base, sw.plant.effects)
    except ConfigError as exc:
        fail("plant.effects", str(exc).removeprefix("extensions: "))
    preset = sw.plant.preset or cfg.preset
    if preset is not None and preset not in plant.presets:
        fail("plant.preset", f"model {cfg.model} has no preset {preset!r} (have: {', '.join(plant.presets)})")
    for name in sw.plant.parameters:
        if name not in plant.parameter_names:
            fail(f"plant.parameters.{name}", f"the true plant has no parameter {name!r}")
    for name in sw.plant.sensors:
        if name not in plant.output_names:
            fail(f"plant.sensors.{name}", f"model {cfg.model} has no output {name!r} (have: {', '.join(plant.output_names)})")


def check_controllers(cfg, sw: SwingupConfig, model, fail, where: str) -> None:
    """Controllers and their balance sections name states and inputs of the model; one run per controller."""
    states = model.state_names
    used = [name for name in CONTROLLER_NAMES if getattr(sw.controllers, name) is not None]
    if sw.controllers.energy is not None and cfg.model != "furuta":
        fail("controllers.energy", f"seed 002's energy swing-up is for the furuta model, not {cfg.model}")
    if sw.controllers.energy is not None and sw.controllers.energy.balance.type == "tvlqr":
        fail("controllers.energy.balance.type", "tvlqr follows an offline plan: only the nmpc controller has one")
    for name in used:
        section = getattr(sw.controllers, name)
        bal = section.balance
        for s in bal.hold_states:
            if s not in states:
                fail(f"controllers.{name}.balance.hold_states", f"model has no state {s!r}")
        if bal.lqr_q is not None and len(bal.lqr_q) != model.nx:
            fail(f"controllers.{name}.balance.lqr_q", f"expected {model.nx} weights, found {len(bal.lqr_q)}")
        if name == "nmpc":
            if section.adapt and (sw.observer.type != "ekf" or not sw.observer.ekf.augment_parameters):
                fail("controllers.nmpc.adapt", "expected observer.type ekf with observer.ekf.augment_parameters "
                     f"(the estimates the NMPC predicts with), found observer.type {sw.observer.type} with "
                     f"{len(sw.observer.ekf.augment_parameters)} augmented parameters")
            ident = section.identify
            if ident is not None and (sw.observer.type != "ekf" or not sw.observer.ekf.augment_parameters):
                fail("controllers.nmpc.identify", "expected observer.type ekf with observer.ekf.augment_parameters "
                     f"(the estimates to re-plan for), found observer.type {sw.observer.type} with "
                     f"{len(sw.observer.ekf.augment_parameters)} augmented parameters")
            for key in ("rest_q", "excite_q"):
                q = getattr(ident, key, None) if ident is not None else None
                if q is not None and len(q) != model.nx:
                    fail(f"controllers.nmpc.identify.{key}", f"expected {model.nx} weights, found {len(q)}")
            known = states + model.input_names
            for w in section.weights:
                if w not in known:
                    fail(f"controllers.nmpc.weights.{w}", f"not a state or input of {model.name} (have: {', '.join(known)})")
            for w in section.terminal.weights:
                if w not in states:
                    fail(f"controllers.nmpc.terminal.weights.{w}", f"model has no state {w!r}")
    run_names = [r.display_name for r in cfg.runs]
    for name in run_names:
        if name not in used:
            raise ConfigError(
                f"{where}: runs: run {name!r} names no controller of swingup.controllers (have: {', '.join(used)})"
            )
    for name in used:
        if name not in run_names:
            raise ConfigError(f"{where}: runs: expected a run named {name!r} for its closed-loop trajectory")
    stems = [Path(r.file).name for r in cfg.runs]
    if len(set(stems)) != len(stems):
        raise ConfigError(f"{where}: runs: two runs write the same file name")
