"""Export of product POMDPs and induced DTMCs to PRISM and DRN, and Storm cross-checks of our probabilities.

This package imports :mod:`exact`; :mod:`exact` never imports it. The construction and the formulas are
documented in ``docs/storm.md``.

Probabilities, in floats or exact rationals
    ProbabilityTables, float_tables, rational_tables, decimal_fraction      model_export.tables
    ActionProbabilities, check_policy, uniform_policy, softmax_policy       model_export.policies
Objects to export
    InducedDTMC, induced_dtmc, forward_probabilities, is_absorbing          model_export.chain
    SplitPOMDP, split_pomdp                                                 model_export.pomdp
Writers (text in, text out)
    dtmc_prism, pomdp_prism                                                 model_export.prism
    dtmc_drn, pomdp_drn                                                     model_export.drn
Storm
    StormModel, build_model                                                 model_export.storm
    StormBounds, storm_bounds                                               model_export.bounds
    Comparison, CrossCheck, crosscheck                                      model_export.checks
Errors
    ExportError, InvalidPolicy, NotRational, StormFailure                   model_export.errors
"""

from .bounds import StormBounds, storm_bounds
from .chain import InducedDTMC, forward_probabilities, induced_dtmc, is_absorbing
from .checks import Comparison, CrossCheck, crosscheck
from .drn import dtmc_drn, pomdp_drn
from .errors import ExportError, InvalidPolicy, NotRational, StormFailure
from .policies import ActionProbabilities, check_policy, softmax_policy, uniform_policy
from .pomdp import SplitPOMDP, split_pomdp
from .prism import dtmc_prism, pomdp_prism
from .storm import StormModel, build_model
from .tables import ProbabilityTables, decimal_fraction, float_tables, rational_tables

__all__ = [
    "ActionProbabilities", "Comparison", "CrossCheck", "ExportError", "InducedDTMC", "InvalidPolicy", "NotRational",
    "ProbabilityTables", "SplitPOMDP", "StormBounds", "StormFailure", "StormModel", "build_model", "check_policy",
    "crosscheck", "decimal_fraction", "dtmc_drn", "dtmc_prism", "float_tables", "forward_probabilities",
    "induced_dtmc", "is_absorbing", "pomdp_drn", "pomdp_prism", "rational_tables", "softmax_policy", "split_pomdp",
    "storm_bounds", "uniform_policy",
]
