"""Experiment runner: YAML -> scene -> control loop -> metrics, figures, replay (``wbcvfi run``)."""

from wbcvfi.runner.config import expand_cases, load_experiment
from wbcvfi.runner.loop import CaseResult, run_case
from wbcvfi.runner.run import run_experiment

__all__ = ["CaseResult", "expand_cases", "load_experiment", "run_case", "run_experiment"]
