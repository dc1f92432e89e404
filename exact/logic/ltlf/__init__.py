"""LTLf tasks and secrets (paper, Section II): formulas, their semantics, and their translation to minimal DFAs.

    parse_formula, Formula, InvalidFormula  syntax tree, parser (precedence table), printer  exact.logic.ltlf.syntax
    satisfies                               the semantics on a finite non-empty trace       exact.logic.ltlf.semantics
    ltlf_dfa, task_secret_dfa               complete minimal DFA over 2^AP (progression)    exact.logic.ltlf.translate
    task_classes_dfa                        the same with a k-class secret (k formulas)     exact.logic.ltlf.translate

Documentation with worked examples: ``docs/ltlf.md``.
"""

from .semantics import satisfies
from .syntax import FALSE, TRUE, Formula, InvalidFormula, as_formula, parse_formula, proposition
from .translate import MAX_PROPOSITIONS, ltlf_dfa, ltlf_table, task_classes_dfa, task_secret_dfa

__all__ = [
    "FALSE",
    "Formula",
    "InvalidFormula",
    "MAX_PROPOSITIONS",
    "TRUE",
    "as_formula",
    "ltlf_dfa",
    "ltlf_table",
    "parse_formula",
    "proposition",
    "satisfies",
    "task_classes_dfa",
    "task_secret_dfa",
]
