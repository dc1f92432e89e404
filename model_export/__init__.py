"""Export of product POMDPs and induced DTMCs to PRISM and DRN, and Storm cross-checks of our probabilities.

This package imports :mod:`exact`; of :mod:`exact`, only the command line and the test kit import it. The
construction and the formulas are documented in ``docs/storm.md``.

Probabilities, in floats or exact rationals (policies: exact.model.tabular.TabularController for exact ones)
    (the one table: exact.model.tables; a product's exact numbers: product.exact, exact.model.product.decimal_product)
    decimal_fraction                                 exact.model.tables
Objects to export
    InducedDTMC, induced_dtmc, forward_probabilities, is_absorbing          model_export.chain
    SplitPOMDP, split_pomdp                                                 model_export.pomdp
Writers (text in, text out)
    dtmc_prism, pomdp_prism                                                 model_export.prism
    dtmc_drn, pomdp_drn                                                     model_export.drn
Storm
    StormModel, build_model                                                 model_export.storm
    StormBounds, storm_bounds, BeliefBounds, belief_bounds                  model_export.bounds
    Comparison, CrossCheck, crosscheck                                      model_export.checks
Errors
    ExportError, StormFailure                                               model_export.errors
"""

from exact.model.tables import decimal_fraction

from .bounds import BeliefBounds, StormBounds, belief_bounds, storm_bounds
from .chain import InducedDTMC, forward_probabilities, induced_dtmc, is_absorbing
from .checks import Comparison, CrossCheck, crosscheck
from .drn import dtmc_drn, pomdp_drn
from .errors import ExportError, StormFailure
from .pomdp import SplitPOMDP, split_pomdp
from .prism import dtmc_prism, pomdp_prism
from .storm import StormModel, build_model

__all__ = [
    # probabilities
    "decimal_fraction",
    # objects to export
    "InducedDTMC",
    "SplitPOMDP",
    "forward_probabilities",
    "induced_dtmc",
    "is_absorbing",
    "split_pomdp",
    # writers
    "dtmc_drn",
    "dtmc_prism",
    "pomdp_drn",
    "pomdp_prism",
    # Storm
    "BeliefBounds",
    "Comparison",
    "CrossCheck",
    "StormBounds",
    "StormModel",
    "belief_bounds",
    "build_model",
    "crosscheck",
    "storm_bounds",
    # errors
    "ExportError",
    "StormFailure",
]
