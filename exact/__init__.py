"""Exact verifier-optimizer for joint control and active perception in POMDPs with temporal-logic tasks.

The public names, by layer (module paths relative to ``exact``; every name imports from ``exact`` itself):

Model and task
    LabeledPOMDP                 labeled POMDP (paper, Definition 1)                          model.pomdp
    DFA, parse_guard             DFA over 2^AP with final and secret states (Def. 3)          logic.dfa
    (ltlf_dfa, task_secret_dfa)  LTLf formulas to minimal DFAs                                logic.ltlf
    ProductPOMDP, build_product  product POMDP, reachable part (Def. 4)                       model.product
    SecretPartition              a secret with k classes (the bit is two)                     model.secret
Controllers
    SoftmaxController, last_observations_controller, FiniteStateController                    model.controllers
    TabularController            a fixed table of action probabilities                        model.tabular
    StateController, state_controller   a softmax policy on the product state                 model.controllers
Engines and results
    evaluate, compile_graph      exact H, P and gradients; the compiled graph                 engines.dispatch
    EngineOptions                an engine and its budgets, observer, cluster, bound          engines.options
    SamplingOptions              the sampled estimator's M, rng and form                      engines.options
    evaluate_per_call            hidden actions and state controllers, per theta              engines.percall
    SequenceGraph, load_graph    the sequence graph, evaluated at any theta; saved, reloaded  engines.graph.compiled
    project_compile              projected nodes, peak memory, seconds of a compile           engines.graph.build
    BuildProjection              the projection's numbers                                     engines.graph.budgets
    evaluate_values, project_value_pass, ValueEvaluation, ValueProjection
                                 the values only, by a forward pass over the frontier         engines.graph.forward
    compile_bounded              at most N nodes a layer: a certified interval for H          engines.bounds.build
    BoundedGraph, BoundedEvaluation   the bounded graph and its interval                      engines.bounds.compiled
    evaluate_tree                the tree of sequences (the oracle of the graph)              engines.tree
    estimate_sequences           size of the tree enumeration, before running it              engines.tree
    evaluate_rational            exact rational arithmetic (P a Fraction, H in closed form)   engines.rational
    Tables, exact_tables         the one table of probabilities (floats or Fractions)         model.tables
    product_from_exact, decimal_product   a product with exact numbers (product.exact)        model.product
    symbolic_evaluation          H and P in closed form in symbolic theta (tiny models)       engines.symbolic
    estimate                     Monte-Carlo estimators (the paper's algorithm)               engines.sampled
    Evaluation                   the result type and the result protocol                      engines.result
    TimeConvention               the two time conventions                                     model.time
Optimisation
    minimize_objective           H - alpha P by L-BFGS-B (or any scipy gradient method),
                                 multi-start; the paper's fixed step (eq. 3)                  optimize.minimize
    minimize_entropy, maximize_success   min H s.t. P >= p; max P s.t. H <= h (SLSQP)         optimize.constrained
    trace_front, Front           the exact H-P front (constrained form or alpha sweep)        optimize.front
The best any controller can do (belief DP over all observation-based controllers)
    optimal_policy, OptimalPolicy   exact optimum of H - alpha P, max P or min H; its policy  optimize.belief_dp
    fully_observable_success     max P over policies that see the state (value iteration)     optimize.success_optimum
    entropy_lower_bound          bound on min H s.t. P >= p (Lagrangian, convex envelope)     optimize.entropy_bound
    optimal_success_rational     max P as an exact Fraction (product.exact)                   optimize.success_optimum
Problems, examples, files
    Problem                      a product, a controller's memory and the settings            model.problem
    load_example                 the built-in examples                                        examples
    load_problem                 a model file (docs/model-format.md)                          io.model_file
    load_policy                  a fixed policy by names (a TabularController)                io.policy_file
    from_prism, from_drn, load_cassandra   PRISM / DRN (stormpy), Cassandra .pomdp            io.storm, io.cassandra
Errors
    ExactError, InvalidArgument, InvalidModel, InvalidAutomaton, InvalidModelFile, EnumerationTooLarge    errors
"""

from .engines.bounds.build import compile_bounded
from .engines.bounds.compiled import BoundedEvaluation, BoundedGraph
from .engines.dispatch import compile_graph, evaluate
from .engines.graph.budgets import BuildProjection
from .engines.graph.build import project_compile
from .engines.graph.compiled import SequenceGraph, load_graph
from .engines.graph.forward import ValueEvaluation, ValueProjection, evaluate_values, project_value_pass
from .engines.options import EngineOptions, SamplingOptions
from .engines.percall import evaluate_per_call
from .engines.rational import evaluate_rational
from .engines.result import Evaluation
from .engines.sampled import estimate
from .engines.symbolic import symbolic_evaluation
from .engines.tree import estimate_sequences, evaluate_tree
from .errors import EnumerationTooLarge, ExactError, InvalidArgument, InvalidAutomaton, InvalidModel, InvalidModelFile
from .examples import load_example
from .io.cassandra import load_cassandra
from .io.model_file import load_problem
from .io.policy_file import load_policy
from .io.storm import from_drn, from_prism
from .logic.dfa import DFA, parse_guard
from .model.controllers import (
    FiniteStateController,
    SoftmaxController,
    StateController,
    last_observations_controller,
    state_controller,
)
from .model.pomdp import LabeledPOMDP
from .model.problem import Problem
from .model.product import ProductPOMDP, build_product, decimal_product, product_from_exact
from .model.secret import SecretPartition
from .model.tables import Tables, exact_tables
from .model.tabular import TabularController
from .model.time import TimeConvention
from .optimize.belief_dp import OptimalPolicy, optimal_policy
from .optimize.constrained import maximize_success, minimize_entropy
from .optimize.entropy_bound import entropy_lower_bound
from .optimize.front import Front, trace_front
from .optimize.minimize import minimize_objective
from .optimize.success_optimum import fully_observable_success, optimal_success_rational

__all__ = [
    # model and task
    "DFA",
    "LabeledPOMDP",
    "ProductPOMDP",
    "SecretPartition",
    "build_product",
    "parse_guard",
    # controllers
    "FiniteStateController",
    "SoftmaxController",
    "StateController",
    "TabularController",
    "last_observations_controller",
    "state_controller",
    # engines and results
    "BoundedEvaluation",
    "BoundedGraph",
    "BuildProjection",
    "EngineOptions",
    "Evaluation",
    "SamplingOptions",
    "SequenceGraph",
    "Tables",
    "TimeConvention",
    "ValueEvaluation",
    "ValueProjection",
    "compile_bounded",
    "compile_graph",
    "decimal_product",
    "estimate",
    "estimate_sequences",
    "evaluate",
    "evaluate_per_call",
    "evaluate_rational",
    "evaluate_tree",
    "evaluate_values",
    "exact_tables",
    "load_graph",
    "product_from_exact",
    "project_compile",
    "project_value_pass",
    "symbolic_evaluation",
    # optimisation
    "Front",
    "maximize_success",
    "minimize_entropy",
    "minimize_objective",
    "trace_front",
    # the best any controller can do
    "OptimalPolicy",
    "entropy_lower_bound",
    "fully_observable_success",
    "optimal_policy",
    "optimal_success_rational",
    # problems, examples, files
    "Problem",
    "from_drn",
    "from_prism",
    "load_cassandra",
    "load_example",
    "load_policy",
    "load_problem",
    # errors
    "EnumerationTooLarge",
    "ExactError",
    "InvalidArgument",
    "InvalidAutomaton",
    "InvalidModel",
    "InvalidModelFile",
]
