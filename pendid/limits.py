"""Fixed caps on the size of what a config may ask pendid to compute.

A config can ask for more memory or time than any machine has: a resampling
step of 1 ns over a 60 s run (6e10 samples, hundreds of GiB), a recording
of 1e9 s, or a billion integrator steps per sample (the step is built as one
CasADi expression, which then never finishes).  pendid estimates the size
before it starts and refuses what crosses these caps, with one line naming
the key, the estimate and the cap.

The caps are fixed (not derived from the machine's memory, so a config is
accepted or refused the same way everywhere) and generous: the longest real
recording pendid has been used on (``../shared/data/qube_servo2_closed_loop``)
has 10 000 samples, 200 times fewer than :data:`MAX_SAMPLES_PER_RUN`.

=========================  ===========  =============================================
cap                        value        what it bounds
=========================  ===========  =============================================
``MAX_SAMPLES_PER_RUN``    2 000 000    samples of one run (after resampling), or of
                                        one recorded run (``duration / dt``)
``MAX_SUBSTEPS``           1 000        integrator steps per sample (``substeps``)
``MAX_INTEGRATOR_STEPS``   100 000 000  integrator steps of one pass over all runs
                                        (samples times substeps, summed over runs)
``MAX_CONFIG_DEPTH``       64           nesting depth of a YAML config or a JSON result
``MAX_CONFIG_NODES``       1 000 000    values (numbers, strings, lists, mappings) in one
=========================  ===========  =============================================
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, Field

from pendid.errors import ConfigError

__all__ = [
    "MAX_SAMPLES_PER_RUN",
    "MAX_SUBSTEPS",
    "MAX_INTEGRATOR_STEPS",
    "MAX_CONFIG_DEPTH",
    "MAX_CONFIG_NODES",
    "check_samples",
    "check_substeps",
    "check_integrator_steps",
]

#: samples of one run, after resampling (arrays of a few doubles per sample and output)
MAX_SAMPLES_PER_RUN = 2_000_000
#: integrator steps per sample: each sample's step is unrolled into one CasADi expression
MAX_SUBSTEPS = 1_000
#: integrator steps of one simulation pass over every run (samples x substeps, summed)
MAX_INTEGRATOR_STEPS = 100_000_000
#: nesting depth of a YAML config or a JSON result document
MAX_CONFIG_DEPTH = 64
#: number of values in a YAML config or JSON result document
MAX_CONFIG_NODES = 1_000_000


def _count(n: float) -> str:
    return f"{n:,.0f}".replace(",", " ") if n < 1e15 else f"{n:.3g}"


def _bytes(n: float) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def substeps_problem(substeps: int) -> str | None:
    """Why ``substeps`` integrator steps per sample is refused, or None (a pydantic validator's text)."""
    if substeps > MAX_SUBSTEPS:
        return (f"expected at most {_count(MAX_SUBSTEPS)} integrator steps per sample (pendid's fixed cap: each "
                "sample's step is built as one CasADi expression)")
    return None


def _substeps_cap(substeps: int) -> int:
    problem = substeps_problem(substeps)
    if problem:
        raise ValueError(problem)
    return substeps


#: a config's ``substeps``: a whole number of integrator steps per sample, 1 to :data:`MAX_SUBSTEPS`
Substeps = Annotated[int, Field(ge=1), AfterValidator(_substeps_cap)]


def check_substeps(substeps: int, *, where: str) -> None:
    """Refuse more than :data:`MAX_SUBSTEPS` integrator steps per sample.

    Raises
    ------
    ConfigError
        ``where: expected at most 1 000 integrator steps per sample ...``.
    """
    problem = substeps_problem(substeps)
    if problem:
        raise ConfigError(f"{where}: {problem}, found {substeps}")


def check_samples(n_samples: float, *, where: str, what: str) -> None:
    """Refuse a run of more than :data:`MAX_SAMPLES_PER_RUN` samples before it is allocated.

    Parameters
    ----------
    n_samples : float
        Estimated number of samples (a float: it may be astronomically large).
    where : str
        File and key that set the size (``cfg.yaml: runs[0].dt``).
    what : str
        How the estimate was made, in words (``60 s at dt = 1e-09 s``).
    """
    if not n_samples <= MAX_SAMPLES_PER_RUN:
        raise ConfigError(
            f"{where}: {what} gives {_count(n_samples)} samples ({_bytes(8.0 * n_samples)} per signal), above "
            f"pendid's fixed cap of {_count(MAX_SAMPLES_PER_RUN)} samples per run"
        )


def check_integrator_steps(n_steps: float, *, where: str, what: str) -> None:
    """Refuse a simulation pass of more than :data:`MAX_INTEGRATOR_STEPS` integrator steps.

    Parameters
    ----------
    n_steps : float
        Samples times sub-steps, summed over the runs.
    where : str
        File and key (``cfg.yaml: simulation.substeps``).
    what : str
        How the estimate was made (``3 runs, 120 000 samples x 1 000 substeps``).
    """
    if not n_steps <= MAX_INTEGRATOR_STEPS:
        raise ConfigError(
            f"{where}: {what} gives {_count(n_steps)} integrator steps per simulation pass, above pendid's fixed cap "
            f"of {_count(MAX_INTEGRATOR_STEPS)}"
        )
