"""Benchmark of the LTLf translation: ours (exact.logic.ltlf: progression, minimisation, guards) against ltlf2dfa
and MONA.

Run:  python benchmarks/ltlf_translation.py [--repeats 20]

For each formula: the best time of ``ltlf_dfa(formula)`` (the finished DFA object: minimal table, shortest guards,
completeness and determinism checked), of ``ltlf_table(formula)`` (the minimal table alone), and of ltlf2dfa's
``to_dfa()`` (its parse, the MONA program, one run of the ``mona`` binary, its dot output with guards simplified by
sympy) and of ``to_dfa(mona_dfa_out=True)`` (the same without the dot output: MONA's own text), all in this process;
the ratios are ours / ltlf2dfa's. Needs ``pip install ltlf2dfa==2.0.0`` and ``apt-get install mona``. ltlf2dfa
writes a shared file inside its install folder: do not run two of these at once.
"""

from __future__ import annotations

import argparse
import shutil

from timing import best_time  # benchmarks/timing.py: best of n runs after a warm-up

from exact.logic.ltlf import ltlf_dfa, ltlf_table, task_secret_dfa

FORMULAS = {
    "paper task": "(!tau -> F a) & (tau -> F p)",
    "5 propositions": "G (a -> F b) & (c U d) & F e",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    if shutil.which("mona") is None:
        raise SystemExit("the baseline needs the mona binary on the PATH: apt-get install mona")
    from ltlf2dfa.parser.ltlf import LTLfParser

    parse = LTLfParser()
    print(
        "| formula | states | ours: DFA (ms) | ours: table (ms) | ltlf2dfa to_dfa (ms) | ltlf2dfa MONA text (ms) "
        "| ratio DFA / to_dfa | ratio table / MONA text |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for label, text in FORMULAS.items():
        ours = best_time(lambda: ltlf_dfa(text), args.repeats)
        table = best_time(lambda: ltlf_table(text), args.repeats)
        theirs = best_time(lambda: parse(text).to_dfa(), args.repeats)
        mona_text = best_time(lambda: parse(text).to_dfa(mona_dfa_out=True), args.repeats)
        print(
            f"| {label}: `{text}` | {ltlf_dfa(text).n_states} | {ours * 1e3:.2f} | {table * 1e3:.2f} | "
            f"{theirs * 1e3:.2f} | {mona_text * 1e3:.2f} | {ours / theirs:.2f} | {table / mona_text:.2f} |"
        )
    joint = best_time(lambda: task_secret_dfa(FORMULAS["paper task"], "tau"), args.repeats)
    print(f"\npaper task x secret tau (task_secret_dfa, 5 states): {joint * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
