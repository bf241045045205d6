"""Structured mixed H2/H-infinity synthesis (CasADi + IPOPT), verification, baselines."""

from .nlp import SolveError, StartResult, SynthesisSolver, frequency_grid
from .plant import Channel, LFTPlant, PlantError, noise_amplifier_plant
from .requirements import (
    Requirement,
    RequirementError,
    SolverOptions,
    SynthesisProblem,
)
from .structures import ControllerStructure, StructureError
from .verify import Verification, h2_norm, hinf_norm, verify

__all__ = [
    "Channel",
    "ControllerStructure",
    "LFTPlant",
    "PlantError",
    "Requirement",
    "RequirementError",
    "SolveError",
    "SolverOptions",
    "StartResult",
    "StructureError",
    "SynthesisProblem",
    "SynthesisSolver",
    "Verification",
    "frequency_grid",
    "h2_norm",
    "hinf_norm",
    "noise_amplifier_plant",
    "verify",
]
